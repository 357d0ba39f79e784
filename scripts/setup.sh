#!/usr/bin/env bash
# Installs topotorch and its development tools into the current Python.
# torch is installed first, pinned to the CPU build that is available
# locally, because an unpinned resolution would pull a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if ! "$PY" -c "import torch" >/dev/null 2>&1; then
    echo "[setup] torch not importable: installing torch==2.13.0 (CPU build)"
    "$PY" -m pip install --quiet "torch==2.13.0"
fi
echo "[setup] installing topotorch with extras dev,sweep,slurm"
"$PY" -m pip install --quiet -e ".[dev,sweep,slurm]"
echo "[setup] done: $("$PY" -c 'import torch, topotorch; print("torch", torch.__version__, "| topotorch", topotorch.__version__)')"
