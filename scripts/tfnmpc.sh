#!/usr/bin/env bash
# One entry point that sets everything up itself (venv + pinned PyPI packages) and then runs:
#   scripts/tfnmpc.sh mission [options]   the paper's mission: ROS 2 nodes as processes, bag, metrics, figures
#   scripts/tfnmpc.sh run [options]       the same closed loop without ROS (pure core)
#   scripts/tfnmpc.sh test [pytest args]  the whole test suite (or only the test files / ids given)
#   scripts/tfnmpc.sh tfnmpc ...          any `tfnmpc` subcommand (fit, solve, run, mission, ...)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
venv="${TFNMPC_VENV:-$root/.venv}"
py="${PYTHON:-python3}"

if ! "$py" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
  echo "tfnmpc: need Python 3.11 (the ROS 2 Jazzy wheels are cp311); set PYTHON=/path/to/python3.11" >&2
  exit 2
fi
stamp="$venv/.tfnmpc-requirements"
want="$(cat requirements.txt requirements-test.txt | sha256sum | cut -d' ' -f1)"
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "tfnmpc: setting up $venv (first run only)" >&2
  "$py" -m venv "$venv"
  if ! "$venv/bin/python" -m pip install -q --disable-pip-version-check -r requirements-test.txt \
       > "$venv/pip-install.log" 2>&1; then
    cat "$venv/pip-install.log" >&2; echo "tfnmpc: package installation failed (log above)" >&2; exit 2
  fi
  echo "$want" > "$stamp"
fi
# The ROS wheels' bootstrapper sets LD_LIBRARY_PATH itself; a parent's copy would point elsewhere.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE LD_LIBRARY_PATH
export PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}"
export AMENT_PREFIX_PATH="$venv"
export MPLBACKEND=Agg
export ROS_LOG_DIR="${ROS_LOG_DIR:-$root/out/ros_log}"
py="$venv/bin/python"

cmd="${1:-mission}"
[ $# -gt 0 ] && shift
case "$cmd" in
  test)    # the whole suite, or only the test files / node ids given (test/test_x.py, test/test_x.py::name)
           where=test
           for a in "$@"; do [[ "$a" != -* && -e "${a%%::*}" ]] && where= && break; done
           exec "$py" -m pytest -p no:cacheprovider -q $where "$@" ;;
  run)     exec "$py" -m tfnmpc_ros.app.cli run "$@" ;;
  mission) exec "$py" -m tfnmpc_ros.app.cli mission "$@" ;;
  tfnmpc)  exec "$py" -m tfnmpc_ros.app.cli "$@" ;;
  *) echo "usage: scripts/tfnmpc.sh {mission|run|test|tfnmpc} [args...]" >&2; exit 2 ;;
esac
