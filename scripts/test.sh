#!/usr/bin/env bash
# The test suite: set up (idempotent), lint (ruff, configured in pyproject.toml), then run pytest.
# Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
. scripts/setup.sh
python -m ruff check .
python -m pytest -q "$@"
