"""Live sound figures (issue 20): Liminal at 48 kHz, 256-frame periods, 8 speakers, against
FluidSynth's own stereo output measured the same way, in the same run.

    python bench/sound.py                 # 60 s of Liminal per output, then 12 notes each for latency
    python bench/sound.py --seconds 170   # the whole piece

Needs FluidSynth's library, JACK-Client and a JACK server: it uses the running one (and says its
rate and period), or starts its own (``jackd --no-realtime -d dummy -r 48000 -p 256``, under a
name of its own, stopped at the end).

1. The piece, live, each output in turn (``kuatro perform liminal --sound jack --speakers
   ring8`` and ``--sound jack``, stereo), as a process of its own, while a recording client in
   this process joins its ports: the kuatro mixer's callback time per period as a share of the
   period (median, p99, from the engine's own clock), JACK's DSP load (the whole graph's time
   per period, sampled twice a second: the same measure for both outputs), xruns over the run
   (JACK's count, the whole graph), and the per-speaker shares of energy.
2. Latency: note-on handed to the output (``play``, ``delay_ms=0``) → its first sample at the
   output port, as the recorder sees it in JACK's frame clock (the attack: the first sample
   above a quarter of the note's peak, less where that measure finds it in the note's own cut
   rendered alone), for 12 notes 1 s apart (the first six new voices, the
   last six heard before), against FluidSynth's own stereo output.
   Target: at most one period + 5 ms.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kuatro.audio.record import JackRecorder, energy_shares  # noqa: E402
from kuatro.plugins.views.midi import jack_running  # noqa: E402

RATE, PERIOD = 48000, 256


def start_jack() -> subprocess.Popen[bytes] | None:
    """A JACK server of our own when none answers (None when one does)."""
    if jack_running():
        return None
    if shutil.which("jackd") is None:
        sys.exit("bench/sound.py: no JACK server answers and jackd is not installed (apt install jackd2)")
    name = f"kuatro-bench-{os.getpid()}"
    os.environ["JACK_DEFAULT_SERVER"] = name
    proc = subprocess.Popen(
        ["jackd", "-n", name, "--no-realtime", "-d", "dummy", "-r", str(RATE), "-p", str(PERIOD)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    for _ in range(50):
        time.sleep(0.2)  # never a busy loop beside jackd
        if jack_running():
            return proc
    proc.kill()
    sys.exit("bench/sound.py: jackd did not answer within 10 s")


def run_piece(seconds: float, speakers: str | None) -> dict[str, object]:
    """One live performance of Liminal, recorded; its figures."""
    n = 8 if speakers else 2
    ports = [f"kuatro:out_{i + 1}" for i in range(n)] if speakers else ["kuatro:left", "kuatro:right"]
    with (
        tempfile.TemporaryDirectory(prefix="kuatro-bench-") as tmp,
        JackRecorder(ports, seconds + 30, name="kuatro-bench") as rec,
    ):
        cmd = [
            sys.executable,
            "-m",
            "kuatro",
            "perform",
            "liminal",
            "--sound",
            "jack",
            "--duration",
            f"{seconds:g}",
            "--seed",
            "0",
            "--midi-file",
            str(Path(tmp) / "bench.mid"),
        ] + (["--speakers", speakers] if speakers else [])
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if not rec.wait_joined(60):
            proc.kill()
            sys.exit(f"bench/sound.py: {', '.join(ports)} never appeared: {proc.communicate()[1][-500:]}")
        xruns0 = rec.xruns
        loads: list[float] = []
        while proc.poll() is None:
            time.sleep(0.5)
            if rec.client is not None:
                loads.append(float(rec.client.cpu_load()))
        out = proc.stdout.read() if proc.stdout else ""  # type: ignore[union-attr]
        err = proc.stderr.read() if proc.stderr else ""  # type: ignore[union-attr]
        if proc.returncode != 0:
            sys.exit(f"bench/sound.py: perform failed: {err[-800:]}")
        xruns = rec.xruns - xruns0
        audio = rec.audio.copy()
    line = next((x for x in out.splitlines() if x.startswith("Sound:")), "")
    figures: dict[str, object] = {
        "sound_line": line,
        "xruns": xruns,
        "dsp_median": float(np.median(loads)) / 100 if loads else float("nan"),
        "dsp_p99": float(np.percentile(loads, 99)) / 100 if loads else float("nan"),
        "shares": energy_shares(audio),
        "peak": float(np.abs(audio).max()),
    }
    return figures


def attack_s(pitch: int) -> float:
    """Where the attack measure finds the note in its own cut (FluidSynth, alone, from its first
    sample): the part of the measured time that is the sound's, not the output's."""
    from kuatro.audio.fluid import VoiceRenderer
    from kuatro.music.render import find_soundfont

    renderer = VoiceRenderer(find_soundfont(), sample_rate=float(RATE))
    try:
        cut = np.zeros(RATE // 5, dtype=np.float32)
        renderer.render(cut, program=0, drum=False, pitch=pitch, velocity=127, on_frames=len(cut))
    finally:
        renderer.close()
    level = np.abs(cut)
    return float(np.flatnonzero(level > 0.25 * level.max())[0]) / RATE


def latency(speakers: str | None, notes: int = 12) -> np.ndarray:
    """Seconds from ``play`` to the note's first sample at the output port, per note."""
    from kuatro.plugins.views.sound import SoundView
    from kuatro.sound import NoteEvent

    client = "kuatro-lat"
    options = {"delay_ms": 0, "client": client, **({"speakers": speakers} if speakers else {"driver": "jack"})}
    view = SoundView(options=options)
    view.open()
    n = len(view.layout) if view.layout is not None else 2
    ports = [f"{client}:out_{i + 1}" for i in range(n)] if speakers else [f"{client}:left", f"{client}:right"]
    calls: list[int] = []
    pitches = [60 + (k % (notes // 2)) for k in range(notes)]  # new voices first, then the same again
    attacks = {p: attack_s(p) for p in set(pitches)}
    try:
        with JackRecorder(ports, notes * 1.0 + 5, name="kuatro-lat-rec") as rec:
            if not rec.wait_joined(20):
                sys.exit(f"bench/sound.py: {ports} never appeared")
            time.sleep(0.5)
            for k in range(notes):
                calls.append(rec.frame_now())
                view.play(
                    NoteEvent(t=float(k), pitch=pitches[k], velocity=127, duration_s=0.15, position=(4.0, 1.5, 0.0))
                )
                time.sleep(1.0)
            time.sleep(0.3)
            audio = np.abs(rec.audio).max(axis=0)
            # JACK plays a period's output one period after the period begins (its output
            # latency, the same for both outputs): a sample's time at the port is the frame time
            # of its period's start, plus its place in it, plus one period.
            out = []
            for call in calls:
                start = rec.index_of(call - PERIOD)  # a note can land in the period under way
                # The note's attack: its first sample above a quarter of its peak (the tail of
                # the note before is far below that; the same measure for both outputs).
                window = audio[start : start + RATE // 5]
                heard = np.flatnonzero(window > 0.25 * float(window.max(initial=0.0)))
                pitch = pitches[len(out)]
                found = (rec.frame_of(start + heard[0]) + PERIOD - call) / RATE if len(heard) else np.nan
                out.append(found - attacks[pitch])
    finally:
        view.close()
    return np.asarray(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="seconds of Liminal per output (the whole piece: 170)")
    ap.add_argument("--speakers", default="ring8")
    args = ap.parse_args()
    jackd = start_jack()
    try:
        import jack

        probe = jack.Client("kuatro-bench-probe", no_start_server=True)
        rate, period = probe.samplerate, probe.blocksize
        probe.close()
        print(
            f"JACK: {rate} Hz, {period}-frame periods ({period / rate * 1000:.2f} "
            f"ms){'' if jackd is None else ', started by the bench'}"
        )
        if (rate, period) != (RATE, PERIOD):
            print(f"  (the figures are for {RATE} Hz / {PERIOD} frames: this server differs)")
        load = os.getloadavg()[0]
        print(f"load average at start: {load:.2f} on {os.cpu_count()} cores\n")
        spatial = run_piece(args.seconds, args.speakers)
        stereo = run_piece(args.seconds, None)
        print(f"1. Liminal, {args.seconds:g} s live")
        print(f"   kuatro, {args.speakers}: {spatial['sound_line'].removeprefix('Sound: ')}")
        for name, f in (("kuatro " + args.speakers, spatial), ("FluidSynth stereo", stereo)):
            print(
                f"   {name:20s} JACK DSP load median {f['dsp_median']:.1%}, p99 {f['dsp_p99']:.1%}; xruns "
                f"{f['xruns']}; peak {f['peak']:.2f}"
            )
        shares = spatial["shares"]  # type: ignore[index]
        print("   per-speaker shares (live): " + " ".join(f"{s:.1%}" for s in shares))  # type: ignore[union-attr]
        lat_k = latency(args.speakers)
        lat_f = latency(None)
        budget = period / rate + 0.005
        print(f"\n2. note-on → first sample at the port (target ≤ one period + 5 ms = {budget * 1000:.1f} ms)")
        for name, lat in (("kuatro " + args.speakers, lat_k), ("FluidSynth stereo", lat_f)):
            ms = lat * 1000
            print(
                f"   {name:20s} median {np.nanmedian(ms):.1f} ms, max {np.nanmax(ms):.1f} ms (new voices "
                f"{np.nanmedian(ms[: len(ms) // 2]):.1f}, heard before {np.nanmedian(ms[len(ms) // 2 :]):.1f})"
            )
        print(f"   kuatro − FluidSynth, medians: {(np.nanmedian(lat_k) - np.nanmedian(lat_f)) * 1000:+.1f} ms")
    finally:
        if jackd is not None:
            jackd.terminate()
            jackd.wait(timeout=10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
