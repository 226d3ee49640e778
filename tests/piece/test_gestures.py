"""Gestures: hysteresis, refractory time, who, timing, composition — on hand-built frames."""

from __future__ import annotations

import numpy as np
import pytest

from kuatro.errors import PieceError
from kuatro.piece.api import (
    Box,
    Cylinder,
    above,
    below,
    distance,
    enters,
    hand,
    inside,
    leaves,
    moves,
    not_,
    offset,
    people_near,
    sequence,
    still,
)
from kuatro.skeleton import HandState

from .conftest import body


def hand_at(y: float, x: float = -0.27, z: float = 2.0) -> np.ndarray:
    return body(HandLeft=(x, y, z))


def test_above_fires_once_per_rise_with_hysteresis(stage):
    g = above("HandLeft", 1.5, hysteresis=0.1, refractory_s=0.0, name="left-hand-rises")
    # Up through 1.5, hovering around it (never back below 1.4), down, and up again.
    heights = [1.0, 1.3, 1.51, 1.48, 1.52, 1.45, 1.55, 1.2, 1.0, 1.6]
    fired = stage.run(g, [{1: hand_at(y)} for y in heights])
    assert [round(f.t * 30) for f in fired] == [2, 9]
    assert fired[0].name == "left-hand-rises"
    assert fired[0].user_id == 1
    assert fired[0].position == pytest.approx((-0.27, 1.51, 2.0))


def test_refractory_time_swallows_a_quick_repeat(stage):
    g = above("HandLeft", "Head", refractory_s=1.0, hysteresis=0.02)
    up, down = {1: hand_at(1.9)}, {1: hand_at(1.0)}
    frames = [down, up, down, up, down] + [down] * 30 + [up]
    fired = stage.run(g, frames)
    # The second rise comes 2 frames after the first: inside the refractory second.
    assert [round(f.t * 30) for f in fired] == [1, 35]


def test_below_another_joint():
    from .conftest import Stage

    g = below("Head", "ShoulderLeft", by=0.0)
    bow = body(Head=(0.0, 1.40, 2.1))
    fired = Stage().run(g, [{0: body()}, {0: body()}, {0: bow}])
    assert len(fired) == 1


def test_someone_who_walks_in_with_a_hand_up_has_not_raised_it(stage):
    g = above("HandLeft", 1.5)
    fired = stage.run(g, [{}, {3: hand_at(1.8)}, {3: hand_at(1.8)}])
    assert fired == []


def test_who_each_fires_for_every_person_and_any_for_one(stage):
    frames = [{1: hand_at(1.0), 2: hand_at(1.0, x=1.0)}, {1: hand_at(1.8), 2: hand_at(1.8, x=1.0)}]
    each = above("HandLeft", 1.5, who="each")
    assert sorted(f.user_id for f in stage.run(each, frames)) == [1, 2]
    from .conftest import Stage

    anyone = above("HandLeft", 1.5, who="any")
    assert [f.user_id for f in Stage().run(anyone, frames)] == [1]


def test_who_all_fires_when_everyone_holds_it(stage):
    g = above("HandLeft", 1.5, who="all")
    frames = [
        {1: hand_at(1.0), 2: hand_at(1.0, x=1.0)},
        {1: hand_at(1.8), 2: hand_at(1.0, x=1.0)},
        {1: hand_at(1.8), 2: hand_at(1.8, x=1.0)},
    ]
    fired = stage.run(g, frames)
    assert len(fired) == 1 and fired[0].user_id is None
    assert fired[0].position == pytest.approx(((-0.27 + 1.0) / 2, 1.8, 2.0))


def test_who_a_given_person_is_counted_by_order_of_appearance(stage):
    g = above("HandLeft", 1.5, who=1)  # the second person to appear
    frames = [{7: hand_at(1.0)}, {7: hand_at(1.0), 4: hand_at(1.0, x=1)}, {7: hand_at(1.8), 4: hand_at(1.8, x=1)}]
    assert [f.user_id for f in stage.run(g, frames)] == [4]


def test_hold_s_needs_the_pose_held(stage):
    g = above("HandLeft", 1.5, hold_s=0.5)
    frames = [{1: hand_at(1.0)}] + [{1: hand_at(1.8)}] * 10 + [{1: hand_at(1.0)}] + [{1: hand_at(1.8)}] * 20
    fired = stage.run(g, frames)
    # 10 frames (0.33 s) is not enough; the second hold fires after 0.5 s.
    assert len(fired) == 1
    assert fired[0].t == pytest.approx((12 + 14) / 30, abs=1e-6)


def test_speed_above_a_threshold_in_a_direction(stage):
    up = moves("HandRight", 1.0, direction="up", name="right-hand-flicks-up")
    down = moves("HandRight", 1.0, direction="down")
    ys = [0.9] * 5 + [0.9 + 0.1 * k for k in range(1, 8)] + [1.6] * 10  # 3 m/s upwards
    frames = [{1: body(HandRight=(0.27, y, 2.0))} for y in ys]
    fired = stage.run(up, frames)
    assert len(fired) == 1 and fired[0].speed_m_s > 1.0
    from .conftest import Stage

    assert Stage().run(down, frames) == []


def test_stillness_of_the_whole_body_ignores_jitter_not_steps(stage):
    g = still(for_s=1.0, within_m=0.05)
    rng = np.random.default_rng(0)
    steps = [{1: body(x=0.1 * k)} for k in range(20)]  # walking: 3 m/s
    jitter = [{1: body(x=1.9) + rng.normal(0, 0.005, (25, 3))} for _ in range(45)]  # 5 mm noise
    fired = stage.run(g, steps + jitter)
    assert len(fired) == 1
    # One second after the last step, plus the lag of the median filter (at most its window).
    assert 19 / 30 + 1.0 <= fired[0].t <= 19 / 30 + 1.0 + 0.25


def test_a_limb_that_glitches_for_a_moment_does_not_break_stillness(stage):
    g = still(for_s=2.0)
    calm = [{1: body()}] * 30
    legs_jump = [
        {
            1: body(
                KneeLeft=(-0.1, 0.5, 2.12),
                KneeRight=(0.1, 0.5, 2.12),
                AnkleLeft=(-0.1, 0.08, 2.12),
                AnkleRight=(0.1, 0.08, 2.12),
                FootLeft=(-0.1, 0.03, 2.22),
                FootRight=(0.1, 0.03, 2.22),
            )
        }
    ] * 20
    fired = stage.run(g, calm + legs_jump + calm)
    assert len(fired) == 1 and fired[0].t == pytest.approx(2.0, abs=0.05)


def test_a_head_turn_is_the_heads_offset_along_the_shoulders(stage):
    turn = offset("Head", "Neck", along=("ShoulderRight", "ShoulderLeft"), beyond=0.05, either_way=True)
    looks_left = body(Head=(-0.08, 1.67, 2.0))  # ShoulderLeft is at -x in this body
    looks_right = body(Head=(0.08, 1.67, 2.0))
    frames = [{1: body()}, {1: looks_left}, {1: body()}] + [{1: body()}] * 20 + [{1: looks_right}]
    assert len(stage.run(turn, frames)) == 2


def test_hand_state_change_settles_before_it_counts(stage):
    g = hand("left", "closed", settle_s=0.1)
    closed, opened = (int(HandState.CLOSED), 0), (int(HandState.OPEN), 0)
    # One flickering frame closed, then closed for good.
    seq = [opened] * 3 + [closed] + [opened] * 3 + [closed] * 6
    fired = stage.run(g, [({1: body()}, {1: h}) for h in seq])
    assert len(fired) == 1
    assert round(fired[0].t * 30) == 9  # closed from frame 7, for 0.1 s (3 frames)


def test_entering_and_leaving(stage):
    e, lv = enters(), leaves()
    frames = [{}, {5: body()}, {5: body()}, {}]
    fired_e, fired_l = [], []
    for m in stage.motions(frames):
        fired_e += e.fires(m)
        fired_l += lv.fires(m)
    assert [f.user_id for f in fired_e] == [5]
    assert [f.user_id for f in fired_l] == [5]
    assert fired_l[0].position == pytest.approx(fired_e[0].position)


def test_distance_between_two_joints(stage):
    clap = distance("HandLeft", "HandRight", below=0.15, name="hands-meet", refractory_s=0)
    apart = body()
    together = body(HandLeft=(0.0, 1.3, 2.3), HandRight=(0.05, 1.3, 2.3))
    assert len(stage.run(clap, [{1: apart}, {1: together}, {1: together}, {1: apart}, {1: together}])) == 2


def test_distance_between_two_people(stage):
    g = people_near(1.0, who="each")
    frames = [{1: body(x=0), 2: body(x=3)}, {1: body(x=0), 2: body(x=0.8)}]
    assert sorted(f.user_id for f in stage.run(g, frames)) == [1, 2]


def test_zones_box_and_cylinder(stage):
    box = inside("HandRight", Box((0.5, 1.0, 1.5), (1.0, 2.0, 2.5)))
    frames = [{1: body()}, {1: body(HandRight=(0.7, 1.5, 2.0))}]
    assert len(stage.run(box, frames)) == 1
    from .conftest import Stage

    circle = inside("SpineBase", Cylinder((2.0, 2.0), 0.5))
    walk = [{1: body(x=x)} for x in np.linspace(0, 2, 20)]
    assert len(Stage().run(circle, walk)) == 1


def test_composition_and_not_and_sequences(stage):
    both_up = above("HandLeft", "Head") & above("HandRight", "Head")
    lowered = not_(above("HandLeft", "Head"))
    arms = body(HandLeft=(-0.3, 1.9, 2.0), HandRight=(0.3, 1.9, 2.0))
    left_only = body(HandLeft=(-0.3, 1.9, 2.0))
    frames = [{1: body()}, {1: left_only}, {1: arms}, {1: body()}]
    assert len(stage.run(both_up, frames)) == 1
    from .conftest import Stage

    assert len(Stage().run(lowered, frames)) == 1
    seq = sequence(above("HandLeft", "Head"), above("HandRight", "Head"), within_s=1.0, refractory_s=0)
    right_only = body(HandRight=(0.3, 1.9, 2.0))
    in_order = [{1: body()}, {1: left_only}, {1: body()}, {1: right_only}]
    wrong_order = [{1: body()}, {1: right_only}, {1: body()}, {1: left_only}]
    assert len(Stage().run(seq, in_order)) == 1
    assert len(Stage().run(seq, wrong_order)) == 0
    too_slow = [{1: body()}, {1: left_only}] + [{1: body()}] * 40 + [{1: right_only}]
    assert len(Stage().run(seq, too_slow)) == 0


def test_sequence_operator_flattens():
    a, b, c = above("HandLeft", 1.5), above("HandRight", 1.5), above("Head", 1.8)
    s = a >> b >> c
    assert s.parts == (a, b, c)


def test_priming_at_a_section_start_ignores_what_is_already_held(stage):
    g = above("HandLeft", 1.5)
    ms = list(
        stage.motions([{1: hand_at(1.0)}, {1: hand_at(1.8)}, {1: hand_at(1.8)}, {1: hand_at(1.0)}, {1: hand_at(1.8)}])
    )
    g.prime(ms[1])
    assert g.fires(ms[1]) == [] and g.fires(ms[2]) == [] and g.fires(ms[3]) == []
    assert len(g.fires(ms[4])) == 1


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: above("HandLeftt", 1.0), "unknown joint 'HandLeftt' (did you mean 'HandLeft'?)"),
        (lambda: above("HandLeft", 1.0, who="everyone"), "who must be"),
        (lambda: moves("FootRight", 1.0, direction="sideways"), "unknown direction 'sideways'"),
        (lambda: Box((0, 0, 0), (1, -1, 1)), "bad zone"),
        (lambda: Cylinder((0, 0), -1.0), "bad zone: Cylinder radius must be positive"),
        (lambda: inside("Head", "the stage"), "bad zone"),
        (lambda: hand("middle", "open"), "a hand is 'left' or 'right'"),
        (lambda: hand("left", "fist"), "unknown hand state 'fist'"),
        (lambda: distance("HandLeft", "HandRight"), "exactly one of below= or above="),
        (lambda: still(for_s=-1), "for_s must be zero or more"),
    ],
)
def test_mistakes_name_this_file_and_line(make, message):
    with pytest.raises(PieceError) as e:
        make()
    assert message in str(e.value)
    assert str(e.value).startswith(f"{__file__}:")


def test_joint_aliases_read_naturally():
    assert above("left-hand", 1.0).focus == above("HandLeft", 1.0).focus == above("hand_left", 1.0).focus
