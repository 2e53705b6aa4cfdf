# For conda users: the same packages as pyproject.toml (tests/test_packaging.py keeps the two in step).
#   conda env create -f environment.yml && conda activate handover_tutorial
name: handover_tutorial
channels:
  - conda-forge
dependencies:
  - python>=3.11
  - pip
  # runtime (pybullet comes from PyPI, below)
  - numpy>=1.26
  - scipy>=1.11.1
  - matplotlib>=3.9
  - tqdm>=4.66
  - pillow>=10
  - threadpoolctl>=3.1
  # notebooks
  - ipywidgets>=8.1
  - jupyterlab>=4.2
  - nbgrader>=0.9.3
  - nbclient>=0.10
  - nbconvert>=7.16.5
  # development
  - pytest>=8
  - nbmake>=1.5.5
  - ruff>=0.17.5
  - hypothesis>=6.100
  - playwright>=1.45
  - pip:
      # conda-forge's pybullet is 3.25, built from a Bullet older than the fix of its joint reaction forces
      # that the wrist sensor needs (pybullet 3.2.7 on PyPI has it; handover_tutorial.sim.bullet checks it)
      - pybullet>=3.2.7
      - -e .
