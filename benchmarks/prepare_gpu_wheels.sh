#!/usr/bin/env bash
# Fill .whl/ (git-ignored) with the wheels benchmarks/gpu_check.sh installs on a GPU machine
# that has its own PyTorch and no registry access. Run it here, then carry .whl with the run.
#
#   bash benchmarks/prepare_gpu_wheels.sh [TORCHRL_VERSION] [TENSORDICT_VERSION]
#
# UNVERIFIED ASSUMPTION (issue 14): the GPU machines hold torch 2.11 (when last read). The pair
# below defaults to the versions maif is tested with here (torchrl 0.14.1 / tensordict 0.14.3,
# on torch 2.14); whether that pair imports and steps MAiFEnv on torch 2.11 was NOT checked
# (that needs a torch 2.11 venv: `pip download "torch==2.11.*" --no-deps`, a large download).
# tensordict ships a compiled extension per Python version: the wheel is fetched for the
# Python version given by GPU_PY (default: this machine's), which must match the GPU machine's.
set -euo pipefail
cd "$(dirname "$0")/.."
TORCHRL=${1:-0.14.1}
TENSORDICT=${2:-0.14.3}
GPU_PY=${GPU_PY:-$(python3 -c 'import sys; print(f"{sys.version_info[0]}{sys.version_info[1]}")')}
rm -rf .whl && mkdir -p .whl
common=(--no-deps --dest .whl --only-binary=:all: --python-version "$GPU_PY"
        --platform manylinux2014_x86_64 --platform manylinux_2_28_x86_64 --platform any)
python3 -m pip download "${common[@]}" "torchrl==$TORCHRL" "tensordict==$TENSORDICT"
# pure-Python dependencies of maif and of torchrl/tensordict that a bare torch install lacks
# omegaconf pins antlr4-python3-runtime 4.9.*, published as an sdist only: build its (pure
# Python) wheel here so the GPU machine needs no build step
python3 -m pip wheel --no-deps --wheel-dir .whl "antlr4-python3-runtime==4.9.3"
# (the versions maif is tested with here)
python3 -m pip download "${common[@]}" hydra-core==1.3.8 omegaconf==2.3.1 \
  cloudpickle pyvers==0.2.3 orjson tqdm hoptorch==0.1.4 gymnasium==1.4.0 farama-notifications
# numba + llvmlite add ~60 MB, over the 64 MiB a run may carry with the tree: only on request
# (without them gpu_check.sh compares CUDA against the torch backend on CPU, and says so)
if [[ "${WITH_NUMBA:-0}" == 1 ]]; then
  python3 -m pip download "${common[@]}" numba==0.68.1 llvmlite==0.50.0
fi
du -sh .whl
