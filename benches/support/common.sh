# Sourced by the benches' scripts (through callgrind.sh for the
# callgrind counts): their error exit, the binaries' check, and a sim run
# in the background that stops at the script's exit. Set WORK (the scratch
# directory, removed at exit unless KEEP is set) after sourcing this, and
# SIM to a sim started in the background.

# die MSG: the script's name and MSG on stderr, exit 1.
die() {
    echo "$(basename "$0"): $*" >&2
    exit 1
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
_bench_cleanup() {
    if [[ -n $SIM ]] && kill -0 "$SIM" 2>/dev/null; then
        kill -INT "$SIM" 2>/dev/null || true
        wait "$SIM" 2>/dev/null || true
    fi
    [[ -n ${KEEP:-} || -z $WORK ]] || rm -rf "$WORK"
}
trap _bench_cleanup EXIT
trap 'exit 130' INT TERM

