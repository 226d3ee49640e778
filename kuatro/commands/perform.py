"""``kuatro perform PIECE`` and ``kuatro pieces`` (SPEC.md §5).

``perform`` runs the fusion core, the sensors (simulated by default: the piece's own
choreography seen by simulated sensors; or ``--sensor`` plugins; or real clients over the network
with ``--listen``), the piece and the views, with a live display on a terminal.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from kuatro import hookimpl
from kuatro.calibration.file import CalibrationSet, load_calibration
from kuatro.clock import Clock, RealClock, VirtualClock
from kuatro.commands.hosting import (
    add_monitor_option,
    build_core,
    monitor_views,
    views_from_options,
    views_from_specs,
    with_mappings,
)
from kuatro.errors import ConfigError, KuatroError, PieceError, PluginError
from kuatro.fusion.identity import REENTER_S
from kuatro.piece.display import display_for
from kuatro.piece.events import EventWriter
from kuatro.piece.keys import key_source
from kuatro.piece.loader import load_piece
from kuatro.piece.mappings import MappingView
from kuatro.piece.performance import Performance
from kuatro.piece.score import Piece
from kuatro.piece.summary import Stopped
from kuatro.piece.timeline import TimelineRecorder, draw_timeline
from kuatro.registry import Plugins
from kuatro.sensor import Sensor
from kuatro.server.installation import Installation, load_installation
from kuatro.server.pipeline import Pipeline
from kuatro.server.server import FusionServer
from kuatro.sound import released
from kuatro.support.validate import destination, host_port, installation_key, output_file, require_module, seed
from kuatro.view import View
from kuatro.viewhost import Show

log = logging.getLogger("kuatro.perform")

FRAME_HZ = 30.0
SIM_SENSORS = 3  # simulated sensors round the stage, as in the paper's installation
SIM_RADIUS_M = 3.0
CHOREOGRAPHY_TAIL_S = 5.0


# ---------------------------------------------------------------------------------------------
# Sensors


def simulated_scene(piece: Piece, seed: int, *, begun: list[str] | None = None) -> Any:
    """The simulated stage for ``piece``: each part of its choreography danced by a simulated
    dancer of its own (part k is person k), seen by the simulator's default sensors. Moves timed
    ``in_section`` are placed at the sections' planned starts; with ``begun`` (the sections
    begun so far) only those sections' moves are, and the others wait for the performance to
    reach them (``kuatro.sim.follow``)."""
    from kuatro.sim.scene import SimScene

    return SimScene.around(
        SIM_SENSORS,
        radius_m=SIM_RADIUS_M,
        dancers=list(piece.written_choreographies),
        seed=seed,
        sections=piece.planned_starts,
        begun=begun,
    )


def section_offset(
    piece: Piece, args: argparse.Namespace, core_options: Mapping[str, Any] | None = None, *, rehearse: bool = True
) -> float:
    """How far into the choreography ``--from-section`` begins (0 without it).

    Moves timed ``in_section`` are placed by the plan, so the plan's start is where they are.
    A choreography timed from the start of the piece says nothing of when a section begins
    (the plan only knows its transitions' timeouts: Liminal's V "at 240 s" of a 160 s dance),
    so, with ``rehearse``, the piece is rehearsed first, muted, on the same simulated dancers
    and seed, with a core of the show's settings (``core_options``: ``core_settings``), until
    the section begins. ``perform`` works it out once, before the show."""
    name = getattr(args, "from_section", None)
    if not name:
        return 0.0
    planned = piece.planned_starts.get(name, 0.0)
    if not rehearse or piece.plans_sections or not piece.written_choreographies:
        return planned
    log.info("from section %r: finding where the dancers are then (the piece rehearsed muted from its start)", name)
    found = rehearsed_start(piece, args.seed, name, core_options)
    if found is None:
        log.warning("from section %r: a rehearsal from the start never reached it; the plan's %.1f s", name, planned)
        return planned
    return found


def rehearsed_start(
    piece: Piece, seed: int, section: str, core_options: Mapping[str, Any] | None = None
) -> float | None:
    """When ``section`` begins in a muted ``--fast`` performance of ``piece`` from its start on
    its simulated dancers (choreography seconds), or None if it never does. ``core_options``:
    the show's core's settings (``core_settings``), so that the rehearsal's people are the
    show's (a dancer back within ``reenter_s`` is herself again in both)."""
    from kuatro.fusion.core import FusionCore
    from kuatro.sim.sensor import scene_sensors
    from kuatro.view import Show

    scene = simulated_scene(piece, seed, begun=None)
    clock = VirtualClock(0.0)
    sensors = scene_sensors(scene, duration_s=piece.end_s + CHOREOGRAPHY_TAIL_S, start=0.0)
    core = FusionCore(scene.true_calibration(), **(core_settings(None) if core_options is None else core_options))
    core.identity.cast(len(piece.written_choreographies))
    began: list[float] = []

    def heard(t: float, event: str, fields: dict[str, Any]) -> None:
        if event == "section" and fields.get("section") == section and not began:
            began.append(clock.now())

    def until_it_begins() -> Iterator[Any]:
        for frame in Pipeline(core, sensors, clock).frames():
            yield frame
            if began:
                return

    performance = Performance(piece, seed=seed, listeners=[heard], show=Show(core=core))
    performance.tracker.cast(len(piece.written_choreographies))
    previous = logging.root.manager.disable
    logging.disable(logging.WARNING)  # the rehearsal is not the show: its lines would be read as the show's
    try:
        performance.run(until_it_begins(), clock)
    finally:
        logging.disable(previous)
        piece.reset()
    return began[0] if began else None


def begun_sections(piece: Piece, from_section: str | None) -> list[str]:
    """The sections whose moves the simulated dancers know at the start: the plan's sections up
    to the first one performed (``from_section``, else the first); the rest wait for the
    performance to begin them."""
    first = from_section or piece.sections[0].name
    names = list(piece.planned_starts)
    return names[: names.index(first) + 1] if first in names else []


def _calibration(args: argparse.Namespace) -> CalibrationSet | None:
    """``--calibration FILE``, or ``none`` (camera space, on purpose), or nothing given."""
    if args.calibration and args.calibration.lower() == "none":
        return CalibrationSet()
    return load_calibration(args.calibration) if args.calibration else None


def core_settings(inst: Installation | None) -> dict[str, Any]:
    """The fusion core's settings for a performance: the installation file's ``grace_s``,
    ``reenter_s`` (``REENTER_S`` unless it says) and ``one_instant``."""
    options: dict[str, Any] = {"reenter_s": REENTER_S}
    if inst is not None and inst.grace_s:
        options["grace_s"] = inst.grace_s
    if inst is not None and inst.reenter_s is not None:
        options["reenter_s"] = inst.reenter_s
    if inst is not None and not inst.one_instant:
        options["instant"] = None  # the views fused as they are (kuatro.fusion.instant)
    return options


def build_sensors(
    args: argparse.Namespace,
    plugins: Plugins,
    piece: Piece,
    clock: Clock | None = None,
    offset_s: float = 0.0,
) -> tuple[list[Sensor], CalibrationSet, str]:
    """The in-process sensors, the calibration and a description of where skeletons come from.
    ``args.calibration`` and ``args.listen`` already hold the installation file's defaults;
    ``offset_s``: how far into the choreography the simulated dancers begin (``section_offset``).

    ``--sensor`` without ``--calibration`` is an error unless every sensor carries its own
    calibration (``simulated`` knows its scene's truth): stage zones and heights mean nothing
    in camera space. ``--calibration none`` says camera space is meant."""
    calibration = _calibration(args)
    if args.sensor:
        sensors: list[Sensor] = []
        for i, spec in enumerate(args.sensor):
            name, _, argument = spec.partition(":")
            cls = plugins.sensor(name)
            if args.fast and cls.realtime_only:
                raise ConfigError(f"--sensor {spec}: {name} runs only in real time; drop --fast")
            sensor = cls(argument or None, seed=args.seed)
            # Plugins name their clients (sim0, sim1, …); two of a kind that would share a
            # name are told apart by their position on the command line.
            if any(s.client_id == sensor.client_id for s in sensors):
                sensor = cls(argument or None, client_id=f"{sensor.client_id}{i}", seed=args.seed)
            sensors.append(sensor)
        if calibration is None:
            calibration = _own_calibration(sensors, args.sensor)
        return sensors, calibration, ", ".join(args.sensor)
    if args.listen:
        return [], calibration or CalibrationSet(), f"network clients on {args.listen}"
    if piece.choreography is None:
        raise PieceError(
            f"{piece.path}: the piece has no choreography for the simulated dancer; give --sensor or --listen"
        )
    from kuatro.sim.sensor import scene_sensors  # the simulator loads only when it is used

    # Moves timed in a section begin when the performance really begins it (the dancers follow
    # it: the perform command subscribes kuatro.sim.follow), not at its planned time.
    begun = begun_sections(piece, getattr(args, "from_section", None)) if piece.plans_sections else None
    scene = simulated_scene(piece, args.seed, begun=begun)
    # The simulation ends a little after the choreography, so a piece whose last gesture
    # never comes still ends ("or when the choreography ends"). From a section on, the dancers
    # begin where the plan puts that section (kuatro.piece.rehearsal).
    start = None
    if offset_s:
        start = (clock.now() if clock is not None else 0.0) - offset_s
        log.info("from section %r: the dancers begin %.1f s into the choreography", args.from_section, offset_s)
    sensors = scene_sensors(scene, duration_s=piece.end_s + CHOREOGRAPHY_TAIL_S, start=start)
    if calibration is None:
        calibration = scene.true_calibration()
    return sensors, calibration, f"{len(sensors)} simulated sensors watching the piece's choreography"


def _follower(performance: Performance, sensors: list[Sensor]) -> Any:
    """The listener that moves the simulated dancers with ``performance``'s sections."""
    from kuatro.sim.follow import SectionFollower

    scene = sensors[0].scene  # type: ignore[attr-defined]  # the simulated sensors of one scene
    return SectionFollower(
        scene,
        sensors,  # type: ignore[arg-type]
        lambda t: (performance.start_t or 0.0) + t,
        tail_s=CHOREOGRAPHY_TAIL_S,
        piece_of=lambda: performance.piece,
    )


# ---------------------------------------------------------------------------------------------
# Views


def build_views(
    args: argparse.Namespace,
    plugins: Plugins,
    midi_file: str | None,
    inst: Installation | None = None,
    *,
    temporary_midi: bool = False,
) -> list[View]:
    """The performance's views: the MIDI view (unless ``--view midi:…`` or the installation file
    names one), then ``views:`` of ``--config``, then ``--view`` and ``--osc-view`` in order.
    A plain ``--view HOST:PORT`` is the ``osc`` view there."""
    named, addresses = views_from_options(args.view, plugins)
    for target in args.osc_view:
        addresses.append(destination(target, "--osc-view"))  # a clear error before anything starts
    listed = views_from_specs(inst.views, plugins) if inst is not None else []
    views: list[View] = []
    if not any(v.name == "midi" for v in [*listed, *named]):
        if "midi" in plugins.views:
            options = {k: v for k, v in (("port", args.midi_port), ("file", midi_file)) if v is not None}
            midi = plugins.view("midi")
            views.append(midi(options=options, temporary=True) if temporary_midi else midi(options=options))
        elif args.midi_port or midi_file:
            raise PluginError("no 'midi' view plugin is installed, so --midi-port/--midi-file/--audio cannot work")
    views += listed + named
    views += [plugins.view("osc")(argument=f"{host}:{port}") for host, port in addresses]
    views += monitor_views(args, plugins, inst)
    with_mappings(inst, views, plugins, add_midi=False)  # perform has its midi view already
    return views


SOUND_CHOICES = ("auto", "off", "jack", "pulseaudio", "alsa", "coreaudio", "dsound")
OFFLINE_HINT = "--fast --audio FILE.wav renders it offline"


def live_speakers(args: argparse.Namespace) -> bool:
    """Whether ``--speakers`` is the live sound's (``--sound`` in real time) or ``--audio``'s."""
    return bool(args.speakers) and not args.audio and not args.fast and args.sound != "off"


def sound_view(args: argparse.Namespace, plugins: Plugins, views: list[View]) -> View | None:
    """The live sound (``--sound``, SPEC §11), opened before the show; None when it stays off.

    ``auto`` plays where FluidSynth's library and a soundfont are found, no ``--midi-port`` is
    named and the clock is real; a sound that cannot start (no library, soundfont, device or
    JACK server) is one line, and the performance goes on with MIDI."""
    mode = args.sound
    if mode == "off" or any(v.name == "sound" for v in views) or "sound" not in plugins.views:
        return None
    if args.fast:
        if mode == "auto":
            return None  # a virtual clock runs faster than sound can
        raise ConfigError(
            f"--sound {mode} plays in real time and --fast runs on a virtual clock: drop one ({OFFLINE_HINT})"
        )
    if mode == "auto" and args.midi_port:
        return None  # the named port's synthesizer plays
    speakers = args.speakers if live_speakers(args) else None
    driver = None if mode == "auto" else mode
    if speakers and driver not in (None, "jack"):
        raise ConfigError(
            f"--speakers {speakers} with --sound: one JACK port per speaker needs --sound jack, not {driver}"
        )
    options: dict[str, Any] = {
        "driver": driver,
        "soundfont": args.soundfont,
        "speakers": speakers,
        "connect": args.connect,
    }
    if mode == "auto" and not speakers:
        tries: list[str | None] = [None, "jack"]  # FluidSynth's default driver, then a running JACK
    else:
        tries = [driver]
    cls = plugins.view("sound")
    reasons: list[str] = []
    for attempt in tries:
        view = cls(options={**options, "driver": attempt})
        try:
            view.open()
        except KuatroError as e:
            view.close()
            reasons.append(str(e))
            if "audio driver" not in str(e):
                break  # no library or no soundfont: another driver will not help
            continue
        return view
    if len(reasons) > 1 and all("audio driver" in r for r in reasons):
        why = "FluidSynth finds no audio output here: neither its default driver nor a JACK server"
    else:
        why = reasons[0]
    log.warning("no live sound (%s); the performance goes on with MIDI, and %s", why, OFFLINE_HINT)
    return None


# ---------------------------------------------------------------------------------------------
# perform


class _Watcher:
    """``--watch``: the script again when it has changed since the last look (the performance
    looks twice a second and at each section boundary); None when unchanged or broken (a broken
    edit is logged in one line and the running version plays on)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.mtime = self._stat()

    def _stat(self) -> float:
        try:
            return os.stat(self.path).st_mtime_ns
        except OSError:
            return math.nan

    def __call__(self) -> Piece | None:
        mtime = self._stat()
        if mtime == self.mtime or math.isnan(mtime):
            return None
        self.mtime = mtime
        try:
            from kuatro.piece.loader import load_piece_file

            return load_piece_file(self.path)
        except KuatroError as e:
            log.error("--watch: not reloading, the script is broken: %s", e)
            return None


def _sigterm_as_interrupt(signum: int, frame: Any) -> None:
    raise Stopped("SIGTERM")  # as Ctrl-C, and the summary says which


def source_ends(args: argparse.Namespace) -> str:
    """What the end of the frames means for this run, in the summary's words."""
    if args.sensor:
        return f"the sensors ended ({', '.join(args.sensor)})"
    if args.listen:
        return "the network input ended"
    return "the choreography ended (the simulated dancers stopped)"


def check_outputs(args: argparse.Namespace) -> None:
    """Every file the performance will write, and what writing it needs, checked before the
    show: a mistake found after it costs the whole performance (issue 11)."""
    if args.midi_file:
        output_file(args.midi_file, "--midi-file")
    if args.events:
        output_file(args.events, "--events")
    if getattr(args, "timeline", None):
        output_file(args.timeline, "--timeline")
        require_module("matplotlib", "--timeline", "plot")
    if args.midi_port:
        require_module("rtmidi", "--midi-port", "midi")
    if args.soundfont is not None and args.sound == "off":
        raise ConfigError("--soundfont is the live sound's: it means nothing with --sound off")
    if args.connect and not (args.sound == "jack" or live_speakers(args)):
        raise ConfigError("--connect joins the live sound's JACK ports: give --sound jack")
    if args.audio:
        output_file(args.audio, "--audio")
        from kuatro.music.render import find_fluidsynth, find_soundfont

        try:
            find_fluidsynth()
            find_soundfont()
        except KuatroError as e:
            raise ConfigError(f"--audio {args.audio}: {e}") from None


def perform(args: argparse.Namespace, plugins: Plugins, *, live: bool | None = None) -> str:
    """Run one performance as the options say; returns why it ended."""
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"--duration {args.duration}: expected a positive number of seconds")
    args.seed = seed(args.seed, "--seed")
    check_outputs(args)
    inst = load_installation(args.config) if args.config else None
    if inst is not None:  # the command line overrides the installation file
        args.calibration = args.calibration or (str(inst.calibration) if inst.calibration else None)
        args.listen = args.listen or inst.listen
    if args.fast and args.listen and not args.sensor:
        raise ConfigError("--fast runs on a virtual clock and cannot wait for network clients (--listen); drop one")
    piece = load_piece(args.piece, plugins)
    if getattr(args, "from_section", None):
        args.from_section = piece.find_section(args.from_section).name  # II or 2 as well as the name
    clock: Clock = VirtualClock(0.0) if args.fast else RealClock()
    options = core_settings(inst)
    # From a section on: where the choreography is then. The simulated dancers begin there (a
    # muted rehearsal finds it, with the show's settings); with real dancers it is the plan's
    # start, where the timeline is drawn from.
    offset = section_offset(piece, args, options, rehearse=not args.sensor and not args.listen)
    sensors, calibration, source = build_sensors(args, plugins, piece, clock, offset)
    # Live re-calibration stays a server feature: a rehearsal must not rewrite the room's file.
    core = build_core(calibration, plugins, calibration_path=args.calibration, recalibrate="off", **options)
    if not args.sensor and not args.listen:
        # The piece's own choreography: the simulation knows which part each body dances, so
        # part k is person(k) however the dancers enter (docs/pieces.md, "Choreography").
        core.identity.cast(len(piece.choreographies))
    network = (
        FusionServer(
            core,
            host_port(args.listen, "--listen", listen=True),
            clock=clock,
            hook=plugins.pm.hook,
            key=installation_key(getattr(args, "key", None)) or (inst.key if inst is not None else None),
        )
        if args.listen
        else None
    )
    speakers = None
    if args.speakers and not live_speakers(args):
        if not args.audio:
            raise ConfigError(
                "--speakers: one channel per speaker of --audio OUT.wav (with --fast), or live: --sound jack "
                "--speakers LAYOUT"
            )
        from kuatro.spatial import load_layout
        from kuatro.spatial.render import SoundRecorder

        speakers = load_layout(args.speakers)
        recorder = SoundRecorder()
    temp_midi: str | None = None
    midi_file = args.midi_file
    if args.audio and not midi_file:
        fd, temp_midi = tempfile.mkstemp(prefix="kuatro-", suffix=".mid")
        os.close(fd)
        midi_file = temp_midi
    try:
        views = build_views(args, plugins, midi_file, inst, temporary_midi=temp_midi is not None)
        if speakers is not None:
            views.append(recorder)
        sound = sound_view(args, plugins, views)
        if sound is not None:
            views.append(sound)
        writer = EventWriter(args.events) if args.events else None
        listeners = [writer] if writer else []
        watcher = _Watcher(Path(piece.path or args.piece)) if args.watch else None
        keys = key_source() if live is not False and sys.stderr.isatty() else None
        performance = Performance(
            piece,
            seed=args.seed,
            views=views,
            listeners=listeners,
            strict=args.debug,
            reload=watcher,
            show=Show(core=core, server=network, clock=clock, calibration_path=args.calibration, hook=plugins.pm.hook),
            from_section=getattr(args, "from_section", None),
            keys=keys,
            source_ends=source_ends(args),
        )
        if not args.sensor and not args.listen:
            performance.tracker.cast(len(piece.choreographies))  # as the identity casts them (above)
            if piece.plans_sections:
                performance.subscribe(_follower(performance, sensors))
        mapper = next((v for v in views if isinstance(v, MappingView)), None)
        if mapper is not None:
            mapper.emit = performance.host.play
        display = display_for(performance, core, live=live, debug=args.debug)
        performance.subscribe(display)
        timeline = TimelineRecorder() if getattr(args, "timeline", None) else None
        if timeline is not None:
            performance.subscribe(timeline)
        log.info(
            "performing %s (%s) — %s%s",
            piece.title,
            piece.path,
            source,
            f"; virtual clock, seed {args.seed}" if args.fast else "",
        )
        pipeline = Pipeline(core, sensors, clock, frame_hz=FRAME_HZ, network=network)
        previous = signal.getsignal(signal.SIGTERM)
        if _in_main_thread():
            signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
        wall = time.perf_counter()
        completed = False
        try:
            with display:  # the live display prints log lines above itself, never over them
                reason = performance.run(pipeline.frames(args.duration), clock, duration_s=args.duration)
            completed = True
        finally:
            if _in_main_thread():
                signal.signal(signal.SIGTERM, previous)
            if writer is not None:
                # A show that ended (or was stopped) wrote whole events: they replace the old
                # file; one that failed leaves it and keeps its own beside it.
                writer.close() if completed else writer.abort()
            close_keys = getattr(keys, "close", None)
            if close_keys is not None:
                close_keys()  # the terminal back as it was
            if network is not None:
                network.close()
            if not completed and performance.summary:
                # An error ended it: what played, and the error, before the error's own line.
                print(performance.summary, flush=True)
        if args.midi_file and not Path(args.midi_file).is_file():
            raise KuatroError(
                f"--midi-file {args.midi_file}: the MIDI file was not written (the error is logged above)"
            )
        log.info(
            "%s: %.1f s of performance in %.1f s of wall time",
            piece.title,
            performance.status.t,
            time.perf_counter() - wall,
        )
        # What played, in words, and where the music went: always said, whatever the log level,
        # after the display has ended; the MIDI file's place is the last line.
        print(performance.summary)
        # Views that failed were disabled mid-show with one log line each: said again here,
        # where it is read, and (with --strict) in the exit status.
        args.view_failures = list(performance.host.failures)
        for failure in args.view_failures:
            print(f"view disabled during the show: {failure}")
        if timeline is not None:
            print(f"timeline: {draw_timeline(performance.piece, timeline, args.timeline, offset_s=offset)}")
        for view in views:
            if view.name == "sound" and hasattr(view, "stats"):
                print(_sound_words(view))
        if args.audio and speakers is not None:
            from kuatro.spatial.render import render_speakers

            # A hosted spatial view over the same speakers lends its law (and its options).
            pan = next((v.pan for v in views if v.name == "spatial" and getattr(v, "layout", None) == speakers), None)
            rendered = render_speakers(released(recorder.events), speakers, args.audio, pan=pan)
            shares = ", ".join(f"{name} {share:.0%}" for name, share in zip(rendered.channels, rendered.shares()))
            log.info(
                "audio rendered to %s: %d channels, one per speaker of %s (energy: %s)",
                args.audio,
                len(speakers),
                args.speakers,
                shares,
            )
        elif args.audio:
            from kuatro.music.render import render_wav

            assert midi_file is not None
            try:
                render_wav(midi_file, args.audio)
            except KuatroError as e:
                if temp_midi is not None:  # the performance is kept, as MIDI, for another try
                    kept, temp_midi = temp_midi, None
                    raise KuatroError(f"--audio {args.audio}: {e} (the performance is kept as MIDI in {kept})") from e
                raise
            log.info("audio rendered to %s", args.audio)
        for view in views:
            path = getattr(view, "file", None)
            if view.name == "midi" and path is not None and str(path) != temp_midi and Path(path).exists():
                print(f"MIDI file: {path}")
        return reason
    finally:
        if temp_midi is not None:
            Path(temp_midi).unlink(missing_ok=True)


def _sound_words(view: View) -> str:
    """One line on what the live sound did (where, notes, late events, xruns, callback time)."""
    stats: dict[str, Any] = view.stats()  # type: ignore[attr-defined]
    words = [getattr(view, "description_line", "sound").removeprefix("sound: ")]
    words.append(f"{stats.get('notes', 0)} notes")
    if stats.get("late"):
        late = stats["late"]
        words.append(f"{late} events later than their time" if late > 1 else "1 event later than its time")
    if "xruns" in stats:
        words.append(f"{stats['xruns']} xruns")
    if "cpu_median" in stats:
        words.append(f"callback {stats['cpu_median']:.1%} of a period (p99 {stats['cpu_p99']:.1%})")
    return "Sound: " + "; ".join(words)


def _own_calibration(sensors: list[Sensor], specs: list[str]) -> CalibrationSet:
    """The calibration the sensors carry themselves (one scene's truth), else ``ConfigError``."""
    scenes = [getattr(s, "scene", None) for s in sensors]
    first = scenes[0] if scenes else None
    if first is not None and hasattr(first, "true_calibration"):
        truth = first.true_calibration()
        # Sensors built from the same options see the same scene (the same seed): its truth
        # holds for all of them when each one's pose is the pose of that scene.
        if all(
            sc is not None and s.client_id in truth.sensors and sc.pose(s.client_id) == first.pose(s.client_id)
            for s, sc in zip(sensors, scenes)
        ):
            return truth
    raise ConfigError(
        f"--sensor {' '.join(specs)}: no calibration, so stage positions (zones, heights) would be camera space; "
        "give --calibration FILE, or --calibration none if camera space is meant"
    )


def _in_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def run_perform(args: argparse.Namespace, plugins: Plugins) -> int:
    reason = perform(args, plugins)
    if reason == "interrupted":
        return 130
    if getattr(args, "strict", False) and getattr(args, "view_failures", None):
        return 1  # the show ran to its end, but not as asked: a view failed (listed above)
    return 0


# ---------------------------------------------------------------------------------------------
# pieces


def list_pieces(plugins: Plugins) -> Iterator[tuple[str, Path, Piece | None, str]]:
    """``(name, path, piece or None, error)`` for every registered piece, by name."""
    for name in sorted(plugins.pieces):
        path = plugins.pieces[name]
        try:
            yield name, path, load_piece(str(path)), ""
        except KuatroError as e:
            yield name, path, None, str(e)


def run_pieces(args: argparse.Namespace, plugins: Plugins) -> int:
    for name, path, piece, error in list_pieces(plugins):
        if piece is None:
            print(f"{name}  (broken: {error})")
            continue
        print(f"{name}  {piece.title}" + (f" — {piece.composer}" if piece.composer else ""))
        print(f"    {path}")
        print(f"    sections: {', '.join(s.name for s in piece.sections)}")
    return 0


def _sound_mode(text: str) -> str:
    """``--sound``: auto, off, or a FluidSynth audio driver's name."""
    word = text.strip().lower()
    if not word or not all(ch.isalnum() or ch in "-_" for ch in word):
        raise argparse.ArgumentTypeError(
            f"expected one of {', '.join(SOUND_CHOICES)} or a FluidSynth audio driver, got {text!r}"
        )
    return word


def _seconds(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None


@hookimpl
def register_commands(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser("perform", help="perform a piece (a name from `kuatro pieces`, or a script)")
    p.add_argument("piece", metavar="PIECE", help="a piece name (see `kuatro pieces`) or the path of a piece script")
    p.add_argument(
        "--sensor",
        action="append",
        default=[],
        metavar="SPEC",
        help="a sensor (simulated, replay:TAKE, kinect2, NAME:ARG); repeatable. Default: simulated sensors watching "
        "the piece's choreography",
    )
    p.add_argument(
        "--calibration",
        metavar="FILE",
        help="calibration file (docs/spec.md §4), or 'none' for camera space; default: the simulated scene's true "
        "calibration (required with --sensor unless the sensor carries its own)",
    )
    p.add_argument(
        "--duration",
        type=_seconds,
        metavar="SECONDS",
        help="stop after this much performance time (default: when the piece ends)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="N",
        help="seed of the simulation and of every chance operation (default 0)",
    )
    p.add_argument(
        "--fast", action="store_true", help="virtual clock: as fast as the machine allows, deterministic for a seed"
    )
    p.add_argument("--midi-port", metavar="NAME", help="send MIDI to this port (or create a virtual one)")
    p.add_argument("--midi-file", metavar="PATH", help="write the performance as a Standard MIDI File")
    p.add_argument(
        "--view",
        action="append",
        default=[],
        metavar="NAME[:ARGUMENT]",
        help="a view plugin (see `kuatro plugins`), e.g. osc:127.0.0.1:9000; repeatable",
    )
    p.add_argument(
        "--osc-view",
        action="append",
        default=[],
        metavar="HOST:PORT",
        help="send the fused scene as OSC to HOST:PORT (short for --view osc:HOST:PORT); repeatable",
    )
    p.add_argument(
        "--config", metavar="FILE", help="installation file (YAML): its views:, calibration, listen and grace_s"
    )
    add_monitor_option(p)
    p.add_argument("--events", metavar="PATH", help="write the events (sections, triggers, notes) as JSON Lines")
    p.add_argument(
        "--listen",
        metavar="HOST:PORT",
        help="accept real sensor clients (kuatro client, other programs) over the network here; without --sensor they "
        "replace the simulated dancer",
    )
    p.add_argument(
        "--key",
        metavar="SECRET",
        help="with --listen: the installation key that registrations must carry (docs/spec.md §9)",
    )
    p.add_argument(
        "--audio", metavar="PATH.wav", help="render the performance to a WAV file with FluidSynth afterwards"
    )
    p.add_argument(
        "--speakers",
        metavar="LAYOUT",
        help="one channel per speaker of LAYOUT (stereo, quad, ring8 or a speakers .yaml), each note panned to where "
        "its gesture happened: of --audio's WAV, or live with --sound jack (JACK ports kuatro:out_1..N)",
    )
    p.add_argument(
        "--sound",
        default="auto",
        type=_sound_mode,
        metavar="auto|off|DRIVER",
        help="play the piece as it happens through FluidSynth: auto (default: where FluidSynth and a soundfont are "
        "found and no --midi-port is named), off, or an audio driver: jack, pulseaudio, alsa, coreaudio, dsound "
        "(docs/spec.md §11)",
    )
    p.add_argument(
        "--soundfont",
        metavar="PATH.sf2",
        help="the live sound's General MIDI soundfont (default: $KUATRO_SOUNDFONT, then the system's, e.g. Debian's "
        "fluid-soundfont-gm)",
    )
    p.add_argument(
        "--connect",
        action="store_true",
        help="with --sound jack: join Kuatro's JACK outputs to the system's playback ports, in order",
    )
    p.add_argument(
        "--timeline",
        metavar="PATH.png",
        help="afterwards, draw the performance against its plan: the parts' moves, the planned and the actual section "
        "times, the triggers and the mappings' values (needs matplotlib: the plot extra)",
    )
    p.add_argument(
        "--watch",
        action="store_true",
        help="reload the piece script when it changes: the playing section takes the edited phrases, patterns, "
        "mappings and cue actions at once (its gestures keep their state); a broken edit keeps the running "
        "version",
    )
    p.add_argument(
        "--from-section",
        metavar="NAME",
        help="begin at this section: its name, its number (2) or its numeral (II); the simulated dancers begin where "
        "the plan puts it",
    )
    p.add_argument(
        "--strict",
        action="store_true",
        help="exit with status 1 when a view failed during the show (it is disabled and the show goes on either way)",
    )
    p.set_defaults(handler=run_perform)
    q = subparsers.add_parser("pieces", help="list the pieces that `kuatro perform` can find")
    q.set_defaults(handler=run_pieces)
