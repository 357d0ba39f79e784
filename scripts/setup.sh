#!/usr/bin/env bash
# Installs topotorch and its development tools into the current Python.
# torch is installed first when it is not importable: TORCH_SPEC (default torch==2.13.0)
# from the index pip is configured with, or from TORCH_INDEX_URL when that is set. The
# build is the index's: a CPU build where the index serves one (as on the CI machine),
# but on Linux PyPI serves the CUDA build (several GB of wheels). CPU only elsewhere:
#   TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu bash scripts/setup.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}
if ! "$PY" -c "import torch" >/dev/null 2>&1; then
    if [ -n "${TORCH_INDEX_URL:-}" ]; then
        echo "[setup] torch not importable: installing $TORCH_SPEC from $TORCH_INDEX_URL"
        "$PY" -m pip install --quiet "$TORCH_SPEC" --index-url "$TORCH_INDEX_URL"
    else
        echo "[setup] torch not importable: installing $TORCH_SPEC (the index pip is configured with)"
        "$PY" -m pip install --quiet "$TORCH_SPEC"
    fi
fi
echo "[setup] installing topotorch with extras dev,sweep,slurm,docs"
"$PY" -m pip install --quiet -e ".[dev,sweep,slurm,docs]"
echo "[setup] done: $("$PY" -c 'import torch, topotorch; print("torch", torch.__version__, "| topotorch", topotorch.__version__)')"
