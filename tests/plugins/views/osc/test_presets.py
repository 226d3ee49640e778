"""The ``osc`` view's presets (SPEC.md §7) and templates: golden datagrams, read back by python-osc
as an independent parser and received by liblo's oscdump; type tags forced whatever the values.

The golden files (tests/plugins/views/osc/golden/osc_PRESET.hex, one datagram per line in hex) are
the exact bytes the view sends for ``golden_frames()``. After an intended change of a preset,
rewrite them with ``KUATRO_WRITE_GOLDEN=1 pytest tests/plugins/views/osc/test_presets.py`` and
review the diff.
"""

from __future__ import annotations

import os
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pythonosc.osc_message import OscMessage
from pythonosc.parsing import osc_types

from conftest import free_udp_port, start_oscdump
from kuatro.errors import ConfigError
from kuatro.plugins.views.osc import OscView
from kuatro.plugins.views.osc.presets import OSCELETON_JOINTS, OSCELETON_UNMAPPED, TOUCHDESIGNER_JOINTS
from kuatro.plugins.views.osc.table import INT, Arg, Message, MessageTable
from kuatro.plugins.views.osc.templates import VALUE_TAGS, TemplateError, parse_template
from kuatro.scene import SceneFrame
from kuatro.server.installation import load_installation
from kuatro.skeleton import JOINT_INDEX, JOINTS, HandState

GOLDEN = Path(__file__).parent / "golden"
PRESETS = ("wekinator", "touchdesigner", "kinectv2-osc", "osceleton")


def golden_frames() -> list[SceneFrame]:
    """Two people arrive (ids 3 and 8), then person 3 is lost. Every coordinate is a multiple of
    1/64, exact in float32, so that decoded values compare exactly. Person 3's ElbowLeft is not
    reported; person 8's Head is inferred (0.5) and ThumbLeft only 0.25 (not tracked)."""
    j = np.arange(25, dtype=float)
    p3 = np.stack([j / 8 - 1.5, 1 + j / 64, 2.5 + j / 32], axis=1)
    p8 = p3 + [0.5, -0.25, 1.0]
    pos = np.stack([p3, p8])
    conf = np.ones((2, 25))
    pos[0, JOINT_INDEX["ElbowLeft"]] = np.nan
    conf[0, JOINT_INDEX["ElbowLeft"]] = 0.0
    conf[1, JOINT_INDEX["Head"]] = 0.5
    conf[1, JOINT_INDEX["ThumbLeft"]] = 0.25
    hands = np.array([[HandState.OPEN, HandState.LASSO], [HandState.UNKNOWN, HandState.CLOSED]], dtype=np.int8)
    first = SceneFrame(
        t=1.0,
        user_ids=np.array([3, 8]),
        positions=pos,
        confidence=conf,
        hands=hands,
        new_users=(3, 8),
        new_user_centres=((-1.5, 1.0, 2.5), (-1.0, 0.75, 3.5)),
    )
    second = SceneFrame(
        t=1.03125, user_ids=np.array([8]), positions=pos[1:], confidence=conf[1:], hands=hands[1:], lost_users=(3,)
    )
    return [first, second]


def encode(argument: str, frames: list[SceneFrame] | None = None, options: dict | None = None) -> list[bytes]:
    view = OscView(argument, options)
    out: list[bytes] = []
    for frame in frames or golden_frames():
        for encoder in view._encoders:
            out.extend(encoder.encode(frame))
    return out


def parsed(data: bytes) -> tuple[str, str, list]:
    """Address, type tags and arguments, as python-osc reads them."""
    address, i = osc_types.get_string(data, 0)
    tags, _ = osc_types.get_string(data, i)
    return address, tags.lstrip(","), OscMessage(data).params


def check_golden(name: str, datagrams: list[bytes]) -> None:
    path = GOLDEN / f"osc_{name}.hex"
    text = "".join(d.hex() + "\n" for d in datagrams)
    if os.environ.get("KUATRO_WRITE_GOLDEN"):
        path.parent.mkdir(exist_ok=True)
        path.write_text(text)
    assert path.exists(), f"{path} is missing: run with KUATRO_WRITE_GOLDEN=1 once and review it"
    assert text == path.read_text(), f"the {name} preset no longer sends the golden datagrams of {path.name}"


# ----------------------------------------------------------------------- golden datagrams


@pytest.mark.parametrize("preset", PRESETS)
def test_each_preset_sends_its_golden_datagrams(preset):
    check_golden(preset, encode(f"127.0.0.1:9,preset={preset}"))


def test_templates_send_their_golden_datagrams():
    check_golden("templates", encode("127.0.0.1:9", options={"templates": TEMPLATES}))


TEMPLATES = [
    "/{user}/{joint}/xyz {x:f} {y:f} {z:f}",
    "/dancer{index}/hand/{hand} {state:s} {state:i} {y:f}",
    "/people/{user} {user:i} {index:f} {x:f} {y:f} {z:f} {t:f}",
]


# ----------------------------------------------------------------------- read back by python-osc


def test_wekinator_sends_75_floats_of_the_first_arrival_and_zeros_for_nobody():
    frames = golden_frames() + [SceneFrame.empty(2.0)]
    msgs = [parsed(d) for d in encode("127.0.0.1:9,preset=wekinator", frames)]
    assert [(a, t) for a, t, _ in msgs] == [("/wek/inputs", "f" * 75)] * 3
    first = frames[0].positions[0].reshape(-1)  # person 3 arrived first (same frame, lower row)
    assert msgs[0][2] == list(np.nan_to_num(first, nan=0.0))
    assert msgs[1][2] == list(frames[1].positions[0].reshape(-1))  # 3 lost: 8 is first now
    assert msgs[2][2] == [0.0] * 75


def test_wekinator_keeps_following_the_earliest_arrival_when_a_lower_id_comes():
    a, b = golden_frames()
    late = SceneFrame(
        t=2.0,
        user_ids=np.array([1, 8]),
        positions=a.positions[::-1],
        confidence=a.confidence,
        hands=a.hands,
        new_users=(1,),
        new_user_centres=((0, 0, 0),),
    )
    msgs = [parsed(d) for d in encode("127.0.0.1:9,preset=wekinator", [b, late])]
    assert msgs[1][2] == list(np.nan_to_num(late.positions[1].reshape(-1)))  # person 8 (row 1), not the newcomer 1


def test_touchdesigner_sends_the_kinect_chop_channels_one_float_each():
    frames = golden_frames()
    view = OscView("127.0.0.1:9,preset=touchdesigner")
    first, second = ([parsed(d) for d in view._encoders[0].encode(f)] for f in frames)
    assert {t for _, t, _ in first + second} == {"f"}
    values = {a: v[0] for a, _, v in first}
    pos = frames[0].positions
    assert values["/p1/id"] == 4.0 and values["/p2/id"] == 9.0  # person id + 1
    assert values["/p1/hand_l:tx"] == pos[0, JOINT_INDEX["HandLeft"], 0]
    assert values["/p1/head:ty"] == pos[0, JOINT_INDEX["Head"], 1]
    assert values["/p2/thumb_r:tz"] == pos[1, JOINT_INDEX["ThumbRight"], 2]
    assert values["/p1/hip:tx"] == pos[0, JOINT_INDEX["SpineBase"], 0]
    assert "/p1/elbow_l:tx" not in values  # not reported: the OSC In CHOP holds its last value
    assert len(first) == 2 * 76 - 3
    assert len(TOUCHDESIGNER_JOINTS) == 25 == len(set(TOUCHDESIGNER_JOINTS))
    # Frame 2: person 3 is lost, p1 goes to 0; person 8 keeps p2 (a slot, as in the CHOP).
    assert ("/p1/id", "f", [0.0]) in second
    assert {a.split("/")[1] for a, _, _ in second if a != "/p1/id"} == {"p2"}


def test_kinectv2_osc_sends_joints_with_tracking_states_and_hands():
    msgs = [parsed(d) for d in encode("127.0.0.1:9,preset=kinectv2-osc")]
    by = {a: (t, v) for a, t, v in msgs[:54]}
    assert len(by) == 54  # 2 people × (25 joints + 2 hands)
    assert by["/bodies/3/joints/Head"] == ("fffs", [-1.125, 1.046875, 2.59375, "Tracked"])
    assert by["/bodies/3/joints/ElbowLeft"] == ("fffs", [0.0, 0.0, 0.0, "NotTracked"])
    assert by["/bodies/8/joints/Head"][1][3] == "Inferred"
    assert by["/bodies/8/joints/ThumbLeft"][1][3] == "NotTracked"  # 0.25: not above halfway to 0.5
    assert by["/bodies/3/hands/Left"] == ("ss", ["Open", "High"])
    assert by["/bodies/3/hands/Right"] == ("ss", ["Lasso", "High"])
    assert by["/bodies/8/hands/Left"] == ("ss", ["Unknown", "Low"])
    assert by["/bodies/8/hands/Right"] == ("ss", ["Closed", "High"])
    assert {a.rsplit("/", 1)[1] for a in by if "/joints/" in a} == set(JOINTS)


def test_osceleton_sends_its_joint_names_scaled_as_osceleton_does():
    frames = golden_frames()
    msgs = [parsed(d) for d in encode("127.0.0.1:9,preset=osceleton")]
    assert msgs[:4] == [
        ("/new_user", "i", [3]),
        ("/new_skel", "i", [3]),
        ("/new_user", "i", [8]),
        ("/new_skel", "i", [8]),
    ]
    assert msgs[-1] == ("/lost_user", "i", [3])
    joints = [(v[0], v[1]) for a, t, v in msgs if a == "/joint" and t == "sifff"]
    assert len(joints) == sum(1 for a, _, _ in msgs if a == "/joint")
    names = {n for n, u in joints if u == 3}
    assert names == set(OSCELETON_JOINTS.values()) - {"l_elbow"}  # ElbowLeft not reported
    assert "head" in {n for n, u in joints if u == 8}  # inferred (0.5) is sent, as in OSCeleton
    head = next(v for a, _, v in msgs if a == "/joint" and v[:2] == ["head", 3])
    x, y, z = frames[0].positions[0, JOINT_INDEX["Head"]]
    assert head[2:] == pytest.approx([(1.28 - x) / 2.56, (1.28 - y) / 2.56, z * 0.78125], abs=1e-6)
    assert set(OSCELETON_UNMAPPED) == {
        "SpineBase",
        "SpineShoulder",
        "HandTipLeft",
        "HandTipRight",
        "ThumbLeft",
        "ThumbRight",
    }
    # Only names OSCeleton documents (its README's list).
    documented = {"head", "neck", "torso"} | {
        f"{s}_{j}"
        for s in "lr"
        for j in ("collar", "shoulder", "elbow", "wrist", "hand", "finger", "hip", "knee", "ankle", "foot")
    }
    assert set(OSCELETON_JOINTS.values()) <= documented


def test_osceleton_in_metres_sends_the_output_frame():
    msgs = [parsed(d) for d in encode("127.0.0.1:9,preset=osceleton,coordinates=metres")]
    head = next(v for a, _, v in msgs if a == "/joint" and v[:2] == ["head", 3])
    assert head[2:] == list(golden_frames()[0].positions[0, JOINT_INDEX["Head"]])


def test_templates_expand_per_joint_hand_and_person():
    msgs = [parsed(d) for d in encode("127.0.0.1:9", options={"templates": TEMPLATES})]
    by = {a: (t, v) for a, t, v in msgs}
    assert by["/3/Head/xyz"] == ("fff", [-1.125, 1.046875, 2.59375])
    assert "/3/ElbowLeft/xyz" not in by
    assert by["/dancer1/hand/right"][0] == "sif" and by["/dancer1/hand/right"][1][:2] == ["lasso", 3]
    assert by["/dancer2/hand/left"][1][:2] == ["unknown", 0]
    assert by["/people/8"] == ("ifffff", [8, 2.0, -1.0, 0.75, 3.5, 1.03125])


# ----------------------------------------------------------------------- forced type tags


_coord = st.one_of(st.integers(-5, 5).map(float), st.floats(-10, 10, allow_nan=False, width=32), st.just(float("nan")))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.lists(_coord, min_size=75, max_size=75), min_size=0, max_size=7), st.data())
def test_type_tags_never_change_with_the_values(people, data):
    """Whole-number, NaN or missing values: every preset keeps its own type tags."""
    n = len(people)
    pos = np.array(people, dtype=float).reshape(n, 25, 3)
    conf = np.array(data.draw(st.lists(st.sampled_from([0.0, 0.5, 1.0]), min_size=25 * n, max_size=25 * n))).reshape(
        n, 25
    )
    hands = np.array(data.draw(st.lists(st.integers(0, 3), min_size=2 * n, max_size=2 * n)), dtype=np.int8).reshape(
        n, 2
    )
    ids = np.arange(n) * 7
    frame = SceneFrame(
        t=0.0,
        user_ids=ids,
        positions=pos,
        confidence=conf,
        hands=hands,
        new_users=tuple(ids.tolist()),
        new_user_centres=((0.0, 0.0, 0.0),) * n,
    )
    expected = {
        "wekinator": lambda a: "f" * 75,
        "touchdesigner": lambda a: "f",
        "kinectv2-osc": lambda a: "fffs" if "/joints/" in a else "ss",
        "osceleton": lambda a: "sifff" if a == "/joint" else "i",
    }
    for preset, tags in expected.items():
        for d in encode(f"127.0.0.1:9,preset={preset}", [frame]):
            address, got, args = parsed(d)
            assert got == tags(address), (preset, address)
            assert all(np.isfinite(v) for v in args if isinstance(v, float))
    assert sum(1 for d in encode("127.0.0.1:9,preset=touchdesigner", [frame]) if parsed(d)[0].endswith("/id")) == min(
        n, 6
    )


# ----------------------------------------------------------------------- options and errors


def test_default_ports_are_the_tools_own():
    assert OscView("preset=wekinator").port == 6448
    assert OscView("preset=kinectv2-osc").port == 12345
    assert OscView("preset=osceleton").port == 7110
    assert OscView("").port == 7001
    assert OscView("127.0.0.1:9000,preset=wekinator").port == 9000


def test_unknown_preset_and_bad_options_are_named():
    with pytest.raises(ConfigError, match=r"unknown preset 'wekinatr' \(did you mean 'wekinator'\?\)"):
        OscView("127.0.0.1:9000,preset=wekinatr")
    with pytest.raises(ConfigError, match="only the osceleton preset"):
        OscView("127.0.0.1:9000,preset=wekinator,coordinates=metres")


@pytest.mark.parametrize(
    ("template", "message"),
    [
        (
            "/{usr}/{joint} {x:f}",
            r"templates\[0\] '/\{usr\}/\{joint\} \{x:f\}': unknown placeholder \{usr\} in the address \(did you mean "
            r"\{user\}\?\)",
        ),
        ("/{user}/{joint} {x:q}", r"x cannot be sent as type tag 'q'; use f$"),
        ("/{user}/{joint} {x:i}", r"x cannot be sent as type tag 'i'"),
        ("/{user} {state:s}", r"\{state:s\} needs \{hand\} in the address"),
        ("/{user}/{joint}/{hand} {x:f}", r"not both"),
        ("/{user} {colour:f}", r"unknown value \{colour\}"),
        ("/{user} x", r"argument 'x' is not \{value:tag\}"),
        ("user {x:f}", r"must start with '/'"),
    ],
)
def test_a_bad_template_is_one_clear_error_with_file_and_line(tmp_path, template, message):
    path = tmp_path / "room.yaml"
    path.write_text(f"views:\n  - midi: {{}}\n  - osc:\n      port: 9000\n      templates: [{template!r}]\n")
    spec = load_installation(path).views[1]
    with pytest.raises(ConfigError, match=message) as e:
        spec.build(OscView)
    assert str(e.value).startswith(f"{path}:5: views.osc: templates[0] ")  # the template's line (issue 21)
    assert "\n" not in str(e.value)


def test_an_installation_file_configures_presets_and_templates(tmp_path):
    path = tmp_path / "room.yaml"
    path.write_text(
        "views:\n  - osc: {host: 127.0.0.1, port: 6449, preset: wekinator}\n  - osc: {templates: ['/{user} {x:f}']}\n"
    )
    a, b = (spec.build(OscView) for spec in load_installation(path).views)
    assert (a.port, a.options.preset) == (6449, "wekinator")
    assert b.options.templates == ["/{user} {x:f}"]


# ----------------------------------------------------------------------- over the network


def oscdump(port: int, send, out: Path) -> list[str]:
    """What liblo's oscdump prints (into the file ``out``) for the datagrams ``send()`` sends to
    ``port``, one line per message: ``ADDRESS TYPETAGS ARGS...`` (without the timetag some
    versions print first)."""
    dump = start_oscdump(port, out)
    try:
        send()
        time.sleep(0.5)
    finally:
        dump.terminate()
        dump.wait(timeout=5)
    return [re.sub(r"^[0-9a-f]{8}\.[0-9a-f]{8} ", "", line) for line in out.read_text().splitlines()]


@pytest.mark.skipif(
    shutil.which("oscdump") is None, reason="liblo's oscdump is not installed (apt install liblo-tools)"
)
def test_oscdump_receives_every_preset_with_the_type_tags_of_spec_section_7(tmp_path):
    """The real view, on a real socket, to a third-party receiver; each line of oscdump names the
    address and the type tags it decoded."""
    expected = {
        "wekinator": ["/wek/inputs " + "f" * 75 + " -1.500000 1.000000 2.500000"],
        "touchdesigner": ["/p1/hand_l:tx f -0.625000", "/p1/head:ty f 1.046875", "/p2/id f 9.000000"],
        "kinectv2-osc": [
            '/bodies/3/joints/Head fffs -1.125000 1.046875 2.593750 "Tracked"',
            '/bodies/8/hands/Right ss "Closed" "High"',
        ],
        "osceleton": ['/joint sifff "head" 3 0.939453 0.091064 2.026367', "/new_user i 8", "/lost_user i 3"],
    }
    for preset, lines in expected.items():
        port = free_udp_port()
        view = OscView(f"127.0.0.1:{port},preset={preset}")

        def send(view: OscView = view) -> None:
            view.open()
            for frame in golden_frames():
                view.update(frame)
            view.close()

        out = oscdump(port, send, tmp_path / f"{preset}.oscdump.txt")
        for line in lines:
            assert any(o.startswith(line) for o in out), (
                f"{preset}: oscdump did not print {line!r}; it printed {out[:4]}"
            )
        # Every datagram arrived, each with the preset's type tags.
        assert len(out) == len(encode(f"127.0.0.1:9,preset={preset}")), preset


# ----------------------------------------------------------------------- parsers and tables

_values = st.sampled_from(sorted(VALUE_TAGS))


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from(["/a/{user}/{joint}", "/b{index}/{hand}", "/c/{user}", "/{joint}"]),
    st.lists(_values, max_size=6),
    st.data(),
)
def test_any_valid_template_sends_exactly_its_type_tags(address, values, data):
    kind = "joint" if "{joint}" in address else "hand" if "{hand}" in address else "person"
    values = [
        v for v in values if not (v == "joint" and kind != "joint") and not (v in ("hand", "state") and kind != "hand")
    ]
    tags = [data.draw(st.sampled_from(VALUE_TAGS[v])) for v in values]
    text = " ".join([address, *(f"{{{v}:{t}}}" for v, t in zip(values, tags))])
    for d in encode("127.0.0.1:9", golden_frames()[:1], options={"templates": [text]}):
        assert parsed(d)[1] == "".join(tags)


@settings(max_examples=200, deadline=None)
@given(st.text(alphabet="/{}:abcdefghijklmnopqrstuvwxyz fis_", max_size=40))
def test_the_template_parser_accepts_or_names_the_problem(text):
    try:
        parse_template(text)
    except TemplateError as e:
        assert str(e).startswith("template") and "\n" not in str(e)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 20), st.sampled_from([(), ("A", "BB"), ("ccccc", "d", "eeeeeeee")])),
        min_size=1,
        max_size=4,
    ),
    st.data(),
)
def test_a_stacked_table_renders_what_its_tables_render_one_by_one(specs, data):
    """Per person (a table each, its own slots), or every person at once: the same bytes."""
    tables, floats, ints = [], [], []
    for n_words, options in specs:
        args = (
            [Arg("f", slot=i) for i in range(n_words)]
            + ([Arg("s", slot=0, options=options)] if options else [])
            + [Arg("i", slot=1, source=INT)]
        )
        tables.append(
            MessageTable([Message(f"/m{len(tables)}", tuple(args)), Message("/const", (Arg("s", value="x"),))])
        )
        floats.append(np.array(data.draw(st.lists(st.floats(-1e3, 1e3, width=32), min_size=20, max_size=20))))
        ints.append(np.array(data.draw(st.lists(st.integers(0, 2), min_size=2, max_size=2))))
    one_by_one = [d for t, f, i in zip(tables, floats, ints) for d in t.datagrams(f, i)]
    stacked = MessageTable.stack(tables, [20] * len(tables), [2] * len(tables))
    assert stacked.datagrams(np.concatenate(floats), np.concatenate(ints)) == one_by_one


def test_bundle_packs_a_frame_into_bundles_python_osc_reads_back(udp_peer):
    from pythonosc.osc_bundle import OscBundle

    view = OscView(f"127.0.0.1:{udp_peer.address[1]},preset=touchdesigner,bundle=1")
    view.open()
    view.update(golden_frames()[0])
    view.close()
    udp_peer.sock.settimeout(0.5)
    bundles = []
    while True:
        try:
            bundles.append(udp_peer.sock.recv(65536))
        except (TimeoutError, BlockingIOError):
            break
    assert all(OscBundle.dgram_is_bundle(b) and len(b) <= 1400 for b in bundles)
    inside = [m.dgram for b in bundles for m in OscBundle(b)]
    assert inside == [d for d in encode("127.0.0.1:9,preset=touchdesigner", golden_frames()[:1])]
