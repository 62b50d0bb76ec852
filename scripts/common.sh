# What scripts/main.sh and scripts/test.sh share (sourced by both): each phase
# is announced and timed, and a summary of the times ends the script, also
# when a phase fails.
#
#   phase NAME COMMAND...   runs COMMAND as the phase NAME
#   setup EXTRAS            creates .venv and installs softsnake with EXTRAS
#                           (the Python dependencies from PyPI, the Rust
#                           extension built by maturin)

PHASES=()

phase() {
    local name=$1 t0=$SECONDS
    shift
    echo "== $name" >&2
    "$@"
    PHASES+=("$(printf '%5d s  %s' $((SECONDS - t0)) "$name")")
    echo "   ($((SECONDS - t0)) s)" >&2
}

_times() {
    local rc=$?
    echo "== times" >&2
    printf '   %s\n' "${PHASES[@]}" >&2
    printf '%8d s  total%s\n' "$SECONDS" "$([ "$rc" -ne 0 ] && echo ", FAILED (exit code $rc)")" >&2
}
trap _times EXIT

setup() {
    phase "create the virtualenv .venv" python3 -m venv .venv
    # shellcheck disable=SC1091
    . .venv/bin/activate
    phase "upgrade pip" python -m pip install -q --upgrade pip
    # pip shows what it downloads (torch and its CUDA libraries are most of it)
    # and then builds the Rust extension (a few minutes the first time)
    phase "download the Python dependencies, build and install softsnake[$1]" \
        python -m pip install --progress-bar on -e ".[$1]"
}
