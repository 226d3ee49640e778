"""``mappings:`` of an installation file (SPEC §12): the dancers to MIDI, OSC and DMX under
``kuatro server`` (no piece) and ``kuatro perform``, with file:line errors."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import mido
import pytest

from kuatro.cli import main
from kuatro.errors import ConfigError
from kuatro.piece.mappings import MappedControl, MappingView
from kuatro.plugins.views.midi import MidiView, jack_running
from kuatro.server.installation import load_installation
from kuatro.testing.frames import FrameBuilder
from kuatro.wire.osc import decode_message


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "room.yaml"
    path.write_text(text)
    return path


def error_of(tmp_path: Path, text: str) -> str:
    from kuatro.piece.mappings import build_mappings

    with pytest.raises(ConfigError) as e:
        build_mappings(load_installation(write(tmp_path, text)).mappings)
    return str(e.value)


@pytest.mark.parametrize(
    ("item", "expected"),
    [
        (
            '{source: "heigth(HandRight)", cc: 1}',
            "room.yaml:3: mappings: source 'heigth(HandRight)': unknown source 'heigth' (did you mean 'height'?)",
        ),
        (
            '{source: "height(HandRigt)", cc: 1}',
            "room.yaml:3: mappings: source 'height(HandRigt)': unknown joint 'HandRigt' (did you mean 'HandRight'?)",
        ),
        ('{source: "height(HandRight, whoo=1)", cc: 1}', "height() has no option 'whoo' (did you mean 'who'?)"),
        ('{source: "distance(person(0), persn(1))", osc: spread}', "unknown source 'persn' (did you mean 'person'?)"),
        (
            '{source: "height(HandRight)", cc: 1, rnage: [0, 1]}',
            "room.yaml:3: mappings: unknown key 'rnage' (did you mean 'range'?)",
        ),
        (
            '{source: "height(HandRight)", cc: 1, curve: expo}',
            "curve is one of linear, exponential, logarithmic, s-curve or an exponent, got 'expo'",
        ),
        ('{source: "height(HandRight)", cc: 200}', "room.yaml:3: mappings: cc is a controller number 0..127, got 200"),
        ('{source: "height(HandRight)", dmx: 600}', "room.yaml:3: mappings: dmx is a DMX channel 1…512, got 600"),
        ('{source: "height(HandRight)", cc: 1, dmx: 2}', "exactly one of cc, bend, aftertouch, osc, dmx, got cc, dmx"),
        ('{source: "height(HandRight)", osc: x, channel: 3}', "channel: is for cc, bend and aftertouch mappings"),
        ('{source: "height(", cc: 1}', "source 'height(': cannot read it"),
    ],
)
def test_mistakes_are_one_line_with_the_file_and_line(tmp_path: Path, item: str, expected: str) -> None:
    message = error_of(tmp_path, f"listen: 127.0.0.1:7000\nmappings:\n  - {item}\n")
    assert expected in message
    assert message.startswith(str(tmp_path / "room.yaml") + ":3: ")


def test_a_mapping_reads_the_hand_and_sends_the_pieces_control_semantics(frame_builder: FrameBuilder) -> None:
    """height(HandRight) over 0.8…2.1 m → CC 1 = round(level × 127), the same as control()."""
    specs = load_installation_text(
        'mappings:\n  - {source: "height(HandRight, who=0)", range: [0.8, 2.1], cc: 1, smooth_s: 0}\n'
    )
    from kuatro.piece.mappings import build_mappings
    from kuatro.skeleton import JOINT_INDEX

    events: list[MappedControl] = []
    view = MappingView(build_mappings(specs), emit=events.append)
    view.open()
    frames = [frame_builder.frame(i / 30, {0: (0.0, 0.0)}) for i in range(30)]
    for frame in frames:
        view.update(frame)
    assert len(events) == 1 and events[0].kind == "midi" and events[0].control == 1  # sent once: no change after
    y = float(frames[-1].positions[0, JOINT_INDEX["HandRight"], 1])
    assert events[0].value == round(min(1, max(0, (y - 0.8) / 1.3)) * 127)


def load_installation_text(text: str) -> list:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "room.yaml"
        path.write_text(text)
        return load_installation(path).mappings


def test_mapping_changes_become_midi_messages_on_the_midi_view(tmp_path: Path) -> None:
    """The mapping → MIDI message step without a MIDI system: the midi view's file."""
    from kuatro.piece.mappings import build_mappings
    from kuatro.viewhost import ViewHost

    specs = load_installation_text(
        'mappings:\n  - {source: "position(HandRight, x)", range: [-1, 1], cc: 7, channel: 2, smooth_s: 0}\n'
    )
    midi = MidiView(options={"file": str(tmp_path / "m.mid")})
    mapper = MappingView(build_mappings(specs))
    host = ViewHost([mapper, midi], strict=True)
    mapper.emit = host.play
    fb = FrameBuilder()
    with host:
        for i, x in enumerate((-1.0, -0.5, 0.0, 0.5, 1.0)):
            frame = fb.frame(i * 0.1, {0: (x, 0.0)})
            host.update(frame)
            host.tick(frame.t)
    ccs = [m for m in mido.MidiFile(tmp_path / "m.mid") if m.type == "control_change" and m.control == 7]
    assert [m.channel for m in ccs] == [2] * len(ccs)
    values = [m.value for m in ccs]
    assert values == sorted(values) and len(set(values)) >= 4  # the hand moves right: CC 7 rises


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def artnet_values(sock: socket.socket, channel: int) -> list[int]:
    sock.settimeout(0.5)
    values = []
    try:
        while True:
            packet = sock.recv(1024)
            assert packet[:8] == b"Art-Net\x00" and packet[8:10] == b"\x00\x50"
            values.append(packet[18 + channel - 1])
    except TimeoutError:
        return values


ROOM = """\
sensors:
  - simulated: {{seed: 3}}
views:
  - midi: {midi}
  - artnet: {{target: "127.0.0.1:{port}"}}
mappings:
  - {{source: "height(HandRight, who=0)", range: [-1.0, 1.5], cc: 1, channel: 0}}
  - {{source: "height(HandRight, who=0)", range: [-1.0, 1.5], dmx: 3, universe: 0}}
"""


def test_server_with_mappings_sends_cc1_and_a_dmx_channel_with_no_piece(tmp_path: Path) -> None:
    """The done-when: ``kuatro server --config room.yaml``, the simulated dancer's hand height
    as CC 1 (in the midi view's file here; on a port in the JACK test) and DMX channel 3 over
    Art-Net to a loopback node."""
    node = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    node.bind(("127.0.0.1", 0))
    port = node.getsockname()[1]
    midi_file = tmp_path / "room.mid"
    config = write(tmp_path, ROOM.format(midi=f"{{file: {midi_file}}}", port=port))
    try:
        assert main(["server", "--config", str(config), "--listen", "127.0.0.1:0", "--duration", "3"]) == 0
        dmx = artnet_values(node, 3)
    finally:
        node.close()
    ccs = [m.value for m in mido.MidiFile(midi_file) if m.type == "control_change" and m.control == 1]
    assert len(ccs) > 10 and len(set(ccs)) > 5, ccs
    assert len(dmx) >= 3 and len(set(dmx)) > 5, dmx
    # The same hand through the same range: CC (0…127) and DMX (0…255) agree at the end.
    assert abs(dmx[-1] / 255 - ccs[-1] / 127) < 0.05


needs_jack = pytest.mark.skipif(
    not jack_running(), reason="no JACK server is running (start one: jackd --no-realtime -d dummy)"
)


@pytest.mark.jack
@needs_jack
def test_server_with_mappings_sends_cc1_to_a_midi_port(tmp_path: Path) -> None:
    import rtmidi

    name = f"kuatro-map-{os.getpid()}"
    midi_in = rtmidi.MidiIn(rtmidi.API_UNIX_JACK, name=f"{name}-listener")
    midi_in.open_virtual_port("in")  # the installation's MIDI port: Kuatro opens it by name
    time.sleep(0.3)
    port = free_port()
    config = write(
        tmp_path, ROOM.format(midi=f"{{port: {name}-listener, backend: mido.backends.rtmidi/UNIX_JACK}}", port=port)
    )
    try:
        assert main(["server", "--config", str(config), "--listen", "127.0.0.1:0", "--duration", "3"]) == 0
        got = []
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            msg = midi_in.get_message()
            if msg is None:
                if got:
                    break
                time.sleep(0.05)
                continue
            got.append(msg[0])
    finally:
        midi_in.close_port()
        midi_in.delete()
    ccs = [m[2] for m in got if m[0] == 0xB0 and m[1] == 1]
    assert len(ccs) > 10 and len(set(ccs)) > 5


def test_dmx_mappings_without_a_lights_view_say_so(tmp_path: Path) -> None:
    config = write(tmp_path, 'mappings:\n  - {source: "height(HandRight)", dmx: 1}\n')
    assert main(["server", "--config", str(config), "--listen", "127.0.0.1:0", "--duration", "0.1"]) == 2


def test_osc_mappings_reach_every_osc_view_without_events(tmp_path: Path) -> None:
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    port = receiver.getsockname()[1]
    config = write(
        tmp_path,
        f"""\
sensors:
  - simulated: {{seed: 3}}
views:
  - osc: {{host: 127.0.0.1, port: {port}, scene: false}}
mappings:
  - {{source: "height(HandRight, who=0)", range: [-1.0, 1.5], osc: hand}}
""",
    )
    try:
        assert main(["server", "--config", str(config), "--listen", "127.0.0.1:0", "--duration", "2"]) == 0
        receiver.settimeout(0.5)
        got = []
        try:
            while True:
                got.append(decode_message(receiver.recv(2048)))
        except TimeoutError:
            pass
    finally:
        receiver.close()
    controls = [m for m in got if m.address == "/kuatro/control"]
    assert controls and {m.args[0] for m in controls} == {"hand"}
    assert all(0.0 <= m.args[1] <= 1.0 for m in controls) and len({m.args[1] for m in controls}) > 3
