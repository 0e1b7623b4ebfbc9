#!/usr/bin/env bash
# mapexrl: one command for the main job, one for the tests.
#
#   ./reproduce.sh [--profile paper|quick] [--from-scratch | --reevaluate] [--no-train] [--only STAGE]
#                                                             run the pipeline (notebooks in order)
#   ./reproduce.sh test [pytest args]                         run the test suite
#   ./reproduce.sh bench [--quick]                            run the benchmarks
#
# Each command first creates/updates the pinned environment in .venv (environment/setup_env.sh;
# instant when it is up to date). Maps are read from $MAPEXRL_DATA, else
# ../shared/data/kth_test_maps; without them the pipeline runs on generated floor plans.
set -euo pipefail
cd "$(dirname "$0")"
root="$(pwd)"

cmd="main"
case "${1:-}" in
  test|bench|main) cmd="$1"; shift ;;
  -h|--help) sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
esac

environment/setup_env.sh
py="${MAPEXRL_VENV:-$root/.venv}/bin/python"
export PYTHONHASHSEED=0

case "$cmd" in
  test)
    exec "$py" -m pytest -q "$@"
    ;;
  bench)
    exec "$py" -m benchmarks "$@"
    ;;
esac

profile="paper"
from_scratch=0
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --profile) profile="${2:?--profile needs quick or paper}"; shift 2 ;;
    --profile=*) profile="${1#*=}"; shift ;;
    --from-scratch) from_scratch=1; shift ;;
    --reevaluate) extra+=(--reevaluate); shift ;;
    --no-train) extra+=(--no-train); shift ;;
    --only) extra+=(--only "${2:?--only needs a stage name}"); shift 2 ;;
    *) echo "error: unknown option '$1' (see ./reproduce.sh --help)" >&2; exit 2 ;;
  esac
done
case "$profile" in quick|paper) ;; *) echo "error: --profile must be quick or paper" >&2; exit 2 ;; esac

exec "$py" -m mapexrl.pipeline --profile "$profile" $([ "$from_scratch" = 1 ] && echo --from-scratch) "${extra[@]}"
