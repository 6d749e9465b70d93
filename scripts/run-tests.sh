#!/usr/bin/env bash
# Lints and runs the whole test suite; fails when no test ran (pytest exit code 5).
set -uo pipefail
cd "$(dirname "$0")/.."
export VTK_SMP_BACKEND_IN_USE=${VTK_SMP_BACKEND_IN_USE:-STDThread}
if [ -z "${LIVERPLAN_DATA:-}" ] && [ -d ../shared/data ]; then
  export LIVERPLAN_DATA=../shared/data
fi
.venv/bin/ruff check . || exit 1
.venv/bin/python -m pytest "$@"
status=$?
if [ "$status" -eq 5 ]; then
  echo "error: pytest collected no test" >&2
  exit 1
fi
exit "$status"
