#!/usr/bin/env bash
# A newcomer's first command: install coopland into ./.venv and fly an emulated
# cooperative landing (two UAVs, one rover), printing a summary and writing a plot.
#   bash scripts/demo.sh [SCENARIO.toml] [extra `emulator run` options]
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    "$PYTHON" -m venv .venv
fi
echo "installing coopland and its pinned dependencies into .venv (log: .venv/install.log) ..."
if ! { .venv/bin/python -m pip install --quiet --upgrade pip \
        && .venv/bin/python -m pip install --quiet -e ".[test]"; } > .venv/install.log 2>&1; then
    cat .venv/install.log
    echo "install failed (see above)" >&2
    exit 2
fi
scenario="${1:-scenarios/paper-9a-two-uav-straight.toml}"
shift || true
mkdir -p out
name="$(basename "$scenario" .toml)"
set +e
.venv/bin/python -m emulator run "$scenario" \
    --json "out/$name.json" --plot "out/$name.png" "$@"
status=$?
set -e
echo "exit status $status (0: every UAV landed, 1: some did not, 2: bad input)"
exit $status
