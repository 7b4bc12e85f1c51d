# shellcheck shell=bash
# Shared helpers for tools/hil and the scripts in tools/hil.d/ (sourced, not run).

# Timestamped progress on stderr, so stdout stays the test output.
log() { printf '[hil %s] %s\n' "$(date +%H:%M:%S)" "$*" >&2; }

# log an error and exit with the given code.
die() {
    local code=$1
    shift
    log "ERROR: $*"
    exit "$code"
}

# Seconds since the epoch, for measuring phases.
now_s() { date +%s; }
