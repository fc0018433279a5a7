#!/usr/bin/env bash
# Idempotent set-up: Debian's libLLVM 19 for Dr.Jit's LLVM backend, a virtual environment in .venv
# with the project installed (editable) and its test extras. A second run only checks and returns.
# Source it (`. scripts/setup.sh`) to get the environment variables in the calling shell.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
llvm=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1
if [ ! -e "$llvm" ]; then
    found=$(ls /usr/lib/*/libLLVM.so.19.1 2>/dev/null | head -n 1 || true)
    if [ -n "$found" ]; then
        llvm="$found"
    else
        echo "[setup] installing Debian's libllvm19 (Dr.Jit's LLVM backend crashes with libLLVM 15)"
        if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; else sudo=""; fi
        $sudo apt-get update -qq
        DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq libllvm19 >/dev/null
        llvm=$(ls /usr/lib/*/libLLVM.so.19.1 | head -n 1)
    fi
fi
export DRJIT_LIBLLVM_PATH="$llvm"
venv="$root/.venv"
if [ ! -x "$venv/bin/python" ]; then
    echo "[setup] creating $venv"
    python3 -m venv "$venv"
fi
stamp="$venv/.doublespot-installed"
want="$(sha256sum "$root/pyproject.toml" | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    echo "[setup] installing doublespot and its dependencies into $venv"
    "$venv/bin/python" -m pip install -q --upgrade pip
    "$venv/bin/python" -m pip install -q -e "$root[test]"
    echo "$want" > "$stamp"
fi
export PATH="$venv/bin:$PATH"
export VIRTUAL_ENV="$venv"
