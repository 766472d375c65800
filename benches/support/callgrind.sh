# Sourced by benches/ir_per_robot.sh and benches/ir_sim_tick.sh: what the
# two callgrind counts share, on top of common.sh. Set WORK (the scratch
# directory, removed at exit unless KEEP is set) after sourcing this.

. "$(dirname "${BASH_SOURCE[0]}")/common.sh"

# need_tools: valgrind, callgrind_annotate and python3, or die.
need_tools() {
    local tool
    for tool in valgrind callgrind_annotate python3; do
        command -v "$tool" >/dev/null || die "$tool is not installed (apt-get install valgrind python3)"
    done
}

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
