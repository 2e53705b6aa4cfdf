"""Shared test set-up: headless figures, and one BLAS thread so parallel work does not oversubscribe 2 cores."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

# Before any test imports numpy: the same arithmetic on every CPU (handover_tutorial/arithmetic.py).
import handover_tutorial  # noqa: E402, F401, I001
