#!/usr/bin/env bash
# Run a command inside the balancin environment: the .venv, the colcon
# workspace (install/setup.bash), the package executables on PATH (colcon puts
# ament_python console scripts in install/<pkg>/lib/<pkg>, which setup.bash does
# not add), the venv's ament index (the ROS wheels keep theirs under .venv/share,
# so `ros2 interface show sensor_msgs/msg/Imu` finds it), and DDS kept on this
# machine (docs/dds-and-executors.md).
#   ./env.sh balancin_launch --duration 10      or      source env.sh
_balancin_top="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# shellcheck disable=SC1091
source "$_balancin_top/.venv/bin/activate"
if [ -f "$_balancin_top/install/setup.bash" ]; then
  # setup.bash reads unset variables; relax nounset while sourcing it
  _balancin_u=$-; set +u
  # shellcheck disable=SC1091
  source "$_balancin_top/install/setup.bash"
  [[ $_balancin_u == *u* ]] && set -u
  for _d in "$_balancin_top"/install/*/lib/balancin_*; do
    [ -d "$_d" ] && PATH="$_d:$PATH"
  done
  export PATH
fi
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$VIRTUAL_ENV:"*) ;;
  *) export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV" ;;
esac
# DDS defaults unless the user chose: one implementation, balancin_common.dds
# (run from the source tree, so it works before the first colcon build too).
eval "$(PYTHONPATH="$_balancin_top/src/balancin_common${PYTHONPATH:+:$PYTHONPATH}" \
        python -m balancin_common.dds)"
unset _d _balancin_u
if [ "${BASH_SOURCE[0]}" = "$0" ]; then
  exec "$@"
fi
