# Source this file (". scripts/env.sh") to get a ROS 2 Jazzy environment with the
# workspace built and sourced. It does the whole set-up on a fresh machine and takes
# seconds when nothing changed.
#
#  * With /opt/ros/jazzy/setup.bash present (and ILC_FORCE_WHEELS unset) it sources that
#    and makes .venv with --system-site-packages for the Python dependencies only.
#  * Otherwise it makes .venv with a supported CPython (3.11-3.13), installs the pinned
#    ROS 2 Jazzy wheels and the Python dependencies, and repairs the wheels' exported
#    CMake include paths, which name the wheel builder's Python.
#  * Then it builds ros2_ws with colcon when a source file changed, and sources it.
#
# Environment: ILC_PYTHON (interpreter to make .venv with), ILC_FORCE_WHEELS=1,
# ILC_VENV (default <repo>/.venv).

_ilc_fail() { echo "setup: error: $*" >&2; return 1; }

_ilc_setup() {
    local repo venv py stamp want have src_hash
    repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)" || return 1
    export ILC_REPO="$repo"
    venv="${ILC_VENV:-$repo/.venv}"
    local system_ros=0
    if [ -z "${ILC_FORCE_WHEELS:-}" ] && [ -f /opt/ros/jazzy/setup.bash ]; then
        system_ros=1
    fi

    # 1. the interpreter
    if [ ! -x "$venv/bin/python" ]; then
        if [ -n "${ILC_PYTHON:-}" ]; then
            py="$ILC_PYTHON"
        elif [ "$system_ros" = 1 ]; then
            py=/usr/bin/python3
        else
            py=""
            local cand
            for cand in python3.12 python3.11 python3.13 python3; do
                if command -v "$cand" >/dev/null 2>&1 &&
                   "$cand" -c 'import sys, venv; sys.exit(0 if (3, 11) <= sys.version_info[:2] <= (3, 13) else 1)' \
                       >/dev/null 2>&1; then
                    py="$cand"; break
                fi
            done
            [ -n "$py" ] || { _ilc_fail "no CPython 3.11-3.13 with venv found (the ROS 2 Jazzy wheels exist only for those); set ILC_PYTHON"; return 1; }
        fi
        echo "setup: creating $venv with $("$py" --version 2>&1)"
        if [ "$system_ros" = 1 ]; then
            "$py" -m venv --system-site-packages "$venv" || { _ilc_fail "could not create $venv"; return 1; }
        else
            "$py" -m venv "$venv" || { _ilc_fail "could not create $venv"; return 1; }
        fi
    fi
    if [ "$system_ros" = 1 ]; then
        # shellcheck disable=SC1091
        . /opt/ros/jazzy/setup.bash || { _ilc_fail "sourcing /opt/ros/jazzy/setup.bash failed"; return 1; }
    fi
    # shellcheck disable=SC1091
    . "$venv/bin/activate" || { _ilc_fail "cannot activate $venv"; return 1; }

    # 2. the packages, reinstalled only when a requirements file changed
    local reqs=("$repo/requirements/python.txt")
    [ "$system_ros" = 1 ] || reqs+=("$repo/requirements/numeric.txt" "$repo/requirements/ros-jazzy.txt")
    if [ "$system_ros" = 1 ] && ! python -c 'import numpy, scipy, matplotlib' 2>/dev/null; then
        _ilc_fail "numpy, scipy or matplotlib missing from the system Python: apt install python3-numpy python3-scipy python3-matplotlib"
        return 1
    fi
    want="$(cat "${reqs[@]}" "$repo/requirements/constraints.txt" | sha256sum | cut -d' ' -f1)-$system_ros"
    stamp="$venv/.ilc-requirements"
    have="$(cat "$stamp" 2>/dev/null)"
    if [ "$want" != "$have" ]; then
        echo "setup: installing Python packages into $venv"
        local args=()
        local r; for r in "${reqs[@]}"; do args+=(-r "$r"); done
        if [ "$system_ros" = 1 ]; then
            python -m pip install -q "${args[@]}" 2>&1 | { grep -v "^WARNING: Location" >&2 || true; }
            [ "${PIPESTATUS[0]}" = 0 ] || { _ilc_fail "pip install failed (see above)"; return 1; }
        else
            python -m pip install -q "${args[@]}" -c "$repo/requirements/constraints.txt" 2>&1 |
                { grep -v "^WARNING: Location" >&2 || true; }
            [ "${PIPESTATUS[0]}" = 0 ] || { _ilc_fail "pip install of the ROS 2 Jazzy wheels failed (see above)"; return 1; }
        fi
        echo "$want" > "$stamp"
    fi

    if [ "$system_ros" = 0 ]; then
        export AMENT_PREFIX_PATH="$venv"
        export CMAKE_PREFIX_PATH="$venv"
        # 3. repair the exported CMake include paths of the wheels (idempotent)
        python "$repo/scripts/repair_wheel_cmake.py" "$venv" || { _ilc_fail "repairing the wheels' CMake paths failed"; return 1; }
    fi
    export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"

    # 4. build the workspace when a source changed
    local ws="$repo/ros2_ws"
    src_hash="$( (cd "$ws/src" && find . -type f ! -name '*.pyc' ! -path '*/__pycache__/*' -print0 | sort -z | xargs -0 sha256sum; python --version) | sha256sum | cut -d' ' -f1)"
    stamp="$ws/install/.ilc-source-hash"
    if [ "$src_hash" != "$(cat "$stamp" 2>/dev/null)" ] || [ ! -f "$ws/install/setup.bash" ]; then
        echo "setup: colcon build in $ws"
        local log="$ws/log/ilc-build.log"
        mkdir -p "$ws/log"
        if ! (cd "$ws" && colcon build --event-handlers console_cohesion- summary- status- \
                --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$venv/bin/python" >"$log" 2>&1); then
            tail -40 "$log" >&2
            _ilc_fail "colcon build failed; full log: $log"; return 1
        fi
        echo "$src_hash" > "$stamp"
    fi
    # shellcheck disable=SC1091
    . "$ws/install/setup.bash" || { _ilc_fail "sourcing $ws/install/setup.bash failed"; return 1; }
    python -c 'import rclpy, rig_msgs.msg, rig_contract.convert, ilc_drivefile, rig_sim' 2>/dev/null ||
        { _ilc_fail "the workspace is built but rclpy/rig_msgs/rig_contract/ilc_drivefile/rig_sim do not import"; return 1; }
    return 0
}

# ROS setup files read unset variables: run without nounset, then restore the caller's flags
case $- in *u*) _ilc_nounset=1; set +u ;; *) _ilc_nounset=0 ;; esac
_ilc_setup
_ilc_status=$?
[ "$_ilc_nounset" = 1 ] && set -u
unset _ilc_nounset
(exit $_ilc_status)
