# What scripts/main.sh and scripts/test.sh share (sourced by both): each phase
# is announced and timed, and a summary of the times ends the script, also
# when a phase fails.
#
#   phase NAME COMMAND...   runs COMMAND as the phase NAME
#   setup EXTRAS            creates .venv and installs softsnake with EXTRAS
#                           (the Python dependencies from PyPI, the Rust
#                           extension built by maturin)
#   record VALUE UNIT NAME  adds a figure of the run to the summary
#
# A run that sets up a fresh .venv (a fresh clone: what the README quotes) also
# writes its summary to docs/timings/<script>.txt, where the README's figures
# are checked against it (scripts/check_claims.py); commit it with the README.

PHASES=()
SUMMARY="docs/timings/$(basename "$0" .sh).txt"
FRESH=$([ -d .venv ] && echo no || echo yes)
STARTED="$(date -u '+%Y-%m-%d %H:%M UTC'), load average $(cut -d' ' -f1 /proc/loadavg)"

record() {
    PHASES+=("$(printf '%7s %-5s %s' "$1" "$2" "$3")")
}

phase() {
    local name=$1 t0=$SECONDS
    shift
    echo "== $name" >&2
    "$@"
    record $((SECONDS - t0)) s "$name"
    echo "   ($((SECONDS - t0)) s)" >&2
}

_times() {
    local rc=$?
    local summary
    summary="$(
        echo "# scripts/$(basename "$0"), started $STARTED; $(nproc) CPUs, load average $(cut -d' ' -f1 /proc/loadavg) at the end; fresh .venv: $FRESH"
        printf '%s\n' "${PHASES[@]}"
        record "$SECONDS" s "total$([ "$rc" -ne 0 ] && echo ", FAILED (exit code $rc)")"
        printf '%s\n' "${PHASES[-1]}"
    )"
    echo "== times" >&2
    echo "$summary" >&2
    if [ "$FRESH" = yes ] && [ -d docs/timings ]; then
        echo "$summary" >"$SUMMARY"
        echo "wrote $SUMMARY" >&2
    fi
}
trap _times EXIT

# the sizes of the files pip downloaded (its "Downloading NAME (SIZE)" lines), in
# MB: in all, torch's CUDA libraries with triton, torch, the rest
_downloads() {
    sed -nE 's/.*Downloading ([^ ]+) \(([0-9.]+) (bytes|kB|MB)\).*/\1 \2 \3/p' "$1" | awk '
        { mb = $2 / ($3 == "MB" ? 1 : $3 == "kB" ? 1e3 : 1e6); n++; all += mb
          if ($1 ~ /^(nvidia|triton)/) cuda += mb; else if ($1 ~ /^torch-/) torch += mb; else rest += mb }
        END { printf "%.1f MB downloaded\n%d files downloaded\n%.1f MB downloaded: nvidia-* and triton\n", all, n, cuda
              printf "%.1f MB downloaded: torch\n%.1f MB downloaded: everything else\n", torch, rest }'
}

setup() {
    local t0=$SECONDS log=target/pip-install.log
    phase "create the virtualenv .venv" python3 -m venv .venv
    # shellcheck disable=SC1091
    . .venv/bin/activate
    phase "upgrade pip" python -m pip install -q --upgrade pip
    # pip shows what it downloads (torch and its CUDA libraries are most of it)
    # and then builds the Rust extension (a few minutes the first time)
    mkdir -p target
    phase "download the Python dependencies, build and install softsnake[$1]" \
        _pip_install "$1" "$log"
    record $((SECONDS - t0)) s "setup"
    while read -r value unit name; do record "$value" "$unit" "$name"; done < <(_downloads "$log")
    record "$(du -sm .venv | cut -f1)" MB ".venv"
}

_pip_install() {
    python -m pip install --progress-bar on -e ".[$1]" | tee "$2"
}
