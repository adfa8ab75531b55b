#!/usr/bin/env bash
# One entry point that sets everything up itself (venv + pinned PyPI packages) and then runs:
#   scripts/tfnmpc.sh mission [options]   the paper's mission: ROS 2 nodes as processes, bag, metrics, figures
#   scripts/tfnmpc.sh run [options]       the same closed loop without ROS (pure core)
#   scripts/tfnmpc.sh test [pytest args]  the test suite (or the test files / ids given)
#   scripts/tfnmpc.sh lint [ruff args]    the linter CI runs (ruff.toml)
#   scripts/tfnmpc.sh tfnmpc ...          any `tfnmpc` subcommand (fit, solve, run, mission, ...)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
cd "$root"
venv="${TFNMPC_VENV:-$root/.venv}"
py="${PYTHON:-python3}"

if ! "$py" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
  echo "tfnmpc: need Python 3.11 (the ROS 2 Jazzy wheels are cp311); set PYTHON=/path/to/python3.11" >&2
  exit 2
fi
stamp="$venv/.tfnmpc-requirements"
want="$(cat requirements.txt requirements-test.txt | sha256sum | cut -d' ' -f1)"
# The tree a venv belongs to: the one that created it, or the tree whose own .venv it is (not a symlink).
# Only that tree's package is installed into it, so a venv shared through TFNMPC_VENV keeps its own.
owner="$venv/.tfnmpc-tree"
if [ ! -x "$venv/bin/python" ]; then
  "$py" -m venv "$venv"
  echo "$root" > "$owner"
fi
if [ ! -e "$owner" ] && [ ! -L "$root/.venv" ] && [ "$(cd "$venv" && pwd -P)" = "$root/.venv" ]; then
  echo "$root" > "$owner"
fi
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "tfnmpc: setting up $venv (first run only)" >&2
  if ! "$venv/bin/python" -m pip install -q --disable-pip-version-check -r requirements-test.txt \
       > "$venv/pip-install.log" 2>&1; then
    cat "$venv/pip-install.log" >&2; echo "tfnmpc: package installation failed (log above)" >&2; exit 2
  fi
  echo "$want" > "$stamp"
fi
# The package itself, editable (PEP 660: entry points in $venv/bin, imports from this tree): so
# $venv/bin/tfnmpc, the node executables and `dask scheduler` / `dask worker` from $venv/bin import
# tfnmpc_ros without PYTHONPATH. Done again when setup.py or setup.cfg change (or it was uninstalled).
estamp="$venv/.tfnmpc-editable"
ewant="$root $(cat setup.py setup.cfg | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$owner" 2>/dev/null)" = "$root" ] && { [ "$(cat "$estamp" 2>/dev/null)" != "$ewant" ] \
     || [ ! -x "$venv/bin/tfnmpc" ]; }; then
  if ! "$venv/bin/python" -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation \
       --use-pep517 -e "$root" > "$venv/pip-install-editable.log" 2>&1; then
    cat "$venv/pip-install-editable.log" >&2; echo "tfnmpc: editable install of $root failed (log above)" >&2
    exit 2
  fi
  echo "$ewant" > "$estamp"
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
  test)    exec "$py" -m pytest -p no:cacheprovider -q "$@" ;;  # no path given: test/ (setup.cfg testpaths)
  lint)    exec "$py" -m ruff check "$@" "$root" ;;
  run)     exec "$py" -m tfnmpc_ros.app.cli run "$@" ;;
  mission) exec "$py" -m tfnmpc_ros.app.cli mission "$@" ;;
  tfnmpc)  exec "$py" -m tfnmpc_ros.app.cli "$@" ;;
  *) echo "usage: scripts/tfnmpc.sh {mission|run|test|lint|tfnmpc} [args...]" >&2; exit 2 ;;
esac
