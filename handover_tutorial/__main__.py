import sys

try:  # Ctrl-C while the libraries still load: the same one line as later on, not an import traceback
    from handover_tutorial.cli import main
except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
    raise SystemExit(130) from None

raise SystemExit(main())
