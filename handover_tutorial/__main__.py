from handover_tutorial.cli import main

raise SystemExit(main())
