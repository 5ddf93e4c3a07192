#!/usr/bin/env bash
# Fill .whl/ (git-ignored) with the wheels benchmarks/gpu_check.sh installs on a GPU machine
# that has its own PyTorch and no registry access. Run it here, then carry .whl with the run.
#
#   bash benchmarks/prepare_gpu_wheels.sh [TORCHRL_VERSION] [TENSORDICT_VERSION]
#
# The GPU machines hold their own torch (2.11.0, Python 3.12, with numba; KINDS.md of the
# device tool). Measured here on a CPU replica (2026-12-20: a Python 3.12 venv with PyPI's
# torch 2.11.0 and no torchrl / tensordict / hydra, then `PYTHON=... gpu_check.sh --cpu` with
# the wheels of this script; reports in benchmarks/results/issue14/): torchrl 0.14.x's
# compiled ops do not load on torch 2.11 (undefined symbol; prioritized replay fails), the
# newest pair whose ops load is torchrl 0.13.3 / tensordict 0.13.0, and maif passes every
# check of gpu_check.sh --cpu with it. Hence the defaults below; for the torch maif is tested
# with here (2.14) pass 0.14.1 0.14.3.
# tensordict ships a compiled extension per Python version: the wheels are fetched for the
# Python version given by GPU_PY (default 312, the GPU machines'), which must match theirs.
set -euo pipefail
cd "$(dirname "$0")/.."
TORCHRL=${1:-0.13.3}
TENSORDICT=${2:-0.13.0}
GPU_PY=${GPU_PY:-312}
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
# (the GPU machines' image has numba; without it gpu_check.sh compares CUDA against the torch
# backend on CPU, and says so)
if [[ "${WITH_NUMBA:-0}" == 1 ]]; then
  python3 -m pip download "${common[@]}" numba==0.68.1 llvmlite==0.50.0
fi
du -sh .whl
