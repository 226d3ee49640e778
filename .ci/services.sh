# Sourced by .ci/run before the tests: start the services that some tests need.
#
# JACK: a server with the dummy driver (no sound card), so that the MIDI view's virtual ports
# can be tested through rtmidi's JACK API, and the live sound's ports per speaker through a
# recording client (pytest marker `jack`; those tests skip with a reason
# when no server answers). Nothing here fails the run: a missing jackd only means skipped tests.
#
# Exports: JACK_NO_START_SERVER=1 (clients never autostart a second server with other
# settings), KUATRO_JACKD_PID (when this script started jackd; kuatro_stop_services ends it).

kuatro_jack_answers() {
    # jack_lsp connects as a client and exits 0 when a server is running.
    if command -v jack_lsp >/dev/null 2>&1; then
        JACK_NO_START_SERVER=1 jack_lsp >/dev/null 2>&1
    else
        python3 -c 'import sys; from kuatro.plugins.views.midi import jack_running; sys.exit(0 if jack_running() else 1)' >/dev/null 2>&1
    fi
}

kuatro_start_jack() {
    export JACK_NO_START_SERVER=1
    if ! command -v jackd >/dev/null 2>&1; then
        echo "services: jackd is not installed; the JACK tests will be skipped" >&2
        return 0
    fi
    if kuatro_jack_answers; then
        echo "services: a JACK server is already running" >&2
        return 0
    fi
    local log="${TMPDIR:-/tmp}/kuatro-jackd.$$.log"
    # 256-frame periods (5.3 ms at 48 kHz): the live sound's tests and bench/sound.py measure at them.
    jackd --no-realtime -d dummy -r 48000 -p 256 >"$log" 2>&1 &
    KUATRO_JACKD_PID=$!
    export KUATRO_JACKD_PID
    # Sleep between polls: a busy loop beside jackd starves it on a small machine.
    local i
    for i in $(seq 1 50); do
        if kuatro_jack_answers; then
            echo "services: jackd (dummy driver, 48 kHz, 256-frame periods) running as pid $KUATRO_JACKD_PID" >&2
            return 0
        fi
        if ! kill -0 "$KUATRO_JACKD_PID" 2>/dev/null; then
            echo "services: jackd exited at start; the JACK tests will be skipped. Its log:" >&2
            tail -n 5 "$log" >&2
            unset KUATRO_JACKD_PID
            return 0
        fi
        sleep 0.2
    done
    echo "services: jackd did not answer within 10 s; the JACK tests will be skipped" >&2
    return 0
}

kuatro_stop_services() {
    if [ -n "${KUATRO_JACKD_PID:-}" ]; then
        kill "$KUATRO_JACKD_PID" 2>/dev/null || true
        wait "$KUATRO_JACKD_PID" 2>/dev/null || true
        unset KUATRO_JACKD_PID
    fi
    return 0
}

kuatro_start_jack || true
