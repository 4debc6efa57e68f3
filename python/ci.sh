#!/usr/bin/env bash
# CI of the Python package: a fresh virtual environment, `pip install
# ./python[test]` (maturin builds the extension from source), the pytest
# suite (with the Ray test on a local 2-CPU Ray), and the README's command.
#
#   bash python/ci.sh          # from anywhere; needs python3 (>= 3.9) and cargo
#
# TLQG_PY_VENV=DIR keeps the environment in DIR (default: a temporary one,
# removed at the end); PYTHON picks the interpreter (default python3).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
py="${PYTHON:-python3}"
start=$(date +%s)

if [[ -n "${TLQG_PY_VENV:-}" ]]; then
  venv="$TLQG_PY_VENV"
else
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
  venv="$tmp/venv"
fi

echo "== python: fresh virtual environment ($("$py" --version))"
"$py" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --upgrade pip
echo "== pip install ./python[test]"
"$venv/bin/python" -m pip install --quiet "$root/python[test]"
echo "   built and installed in $(( $(date +%s) - start )) s"

echo "== pytest python/tests"
# From the repository root, where no `tlqg` folder shadows the installed package.
cd "$root"
"$venv/bin/python" -m pytest -q -p no:cacheprovider python/tests

echo "== python -c \"import tlqg; print(tlqg.plan().objective)\""
out="$("$venv/bin/python" -c "import tlqg; print(tlqg.plan().objective)")"
echo "$out"
if [[ "$out" != 2.1815121* ]]; then
  echo "expected the paper's objective 2.1815121, got $out" >&2
  exit 1
fi
echo "== python CI done in $(( $(date +%s) - start )) s"
