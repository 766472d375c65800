# Sourced by benches/ir_per_robot.sh and benches/ir_sim_tick.sh: what the
# two callgrind counts share. Set WORK (the scratch directory, removed at
# exit unless KEEP is set) after sourcing this.

# die MSG: the script's name and MSG on stderr, exit 1.
die() {
    echo "$(basename "$0"): $*" >&2
    exit 1
}

# need_tools: valgrind, callgrind_annotate and python3, or die.
need_tools() {
    local tool
    for tool in valgrind callgrind_annotate python3; do
        command -v "$tool" >/dev/null || die "$tool is not installed (apt-get install valgrind python3)"
    done
}

# need_binaries DIR: sim-process and robot-process built in DIR, or die.
need_binaries() {
    local b
    for b in sim-process robot-process; do
        [[ -x $1/$b ]] || die "no $1/$b (cargo build --release first)"
    done
}

# A sim still running at exit (Ctrl-C) is stopped, and it stops its robot
# processes; then WORK goes.
SIM=
WORK=
_callgrind_cleanup() {
    if [[ -n $SIM ]] && kill -0 "$SIM" 2>/dev/null; then
        kill -INT "$SIM" 2>/dev/null || true
        wait "$SIM" 2>/dev/null || true
    fi
    [[ -n ${KEEP:-} || -z $WORK ]] || rm -rf "$WORK"
}
trap _callgrind_cleanup EXIT
trap 'exit 130' INT TERM

# run_sim WHAT LOG CMD...: runs CMD (a sim) in the background, so that the
# exit trap can stop it, and waits; if it fails, LOG's tail and "WHAT
# failed".
run_sim() {
    local what=$1 log=$2 rc=0
    shift 2
    "$@" >"$log" 2>&1 &
    SIM=$!
    wait "$SIM" || rc=$?
    SIM=
    if [[ $rc -ne 0 ]]; then
        tail -5 "$log" >&2
        die "$what failed (exit $rc)"
    fi
}
