"""Draws docs/coordinates.png: a sensor's camera space, the stage frame and ADM-OSC's axes.

python docs/make_coordinates_figure.py      # needs matplotlib (pip install 'kuatro[plot]')
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kuatro.skeleton import JOINT_INDEX  # noqa: E402
from kuatro.testing.frames import STANDING  # noqa: E402

OUT = Path(__file__).with_name("coordinates.png")
BONES = [
    ("Head", "Neck"),
    ("Neck", "SpineShoulder"),
    ("SpineShoulder", "SpineMid"),
    ("SpineMid", "SpineBase"),
    ("SpineShoulder", "ShoulderLeft"),
    ("ShoulderLeft", "ElbowLeft"),
    ("ElbowLeft", "HandLeft"),
    ("SpineShoulder", "ShoulderRight"),
    ("ShoulderRight", "ElbowRight"),
    ("ElbowRight", "HandRight"),
    ("SpineBase", "HipLeft"),
    ("HipLeft", "KneeLeft"),
    ("KneeLeft", "FootLeft"),
    ("SpineBase", "HipRight"),
    ("HipRight", "KneeRight"),
    ("KneeRight", "FootRight"),
]


def arrow(ax, origin, d, text, colour):  # noqa: ANN001
    ax.annotate(
        "",
        xy=(origin[0] + d[0], origin[1] + d[1]),
        xytext=origin,
        arrowprops={"arrowstyle": "->", "color": colour, "lw": 2},
    )
    ax.text(origin[0] + 1.12 * d[0], origin[1] + 1.12 * d[1], text, color=colour, ha="center", va="center", fontsize=11)


def main() -> None:
    fig, (top, front) = plt.subplots(1, 2, figsize=(12, 5.6))
    # Seen from above: x to the right of the page is stage +x, z up the page is stage +z (upstage).
    top.set_title("Stage frame from above (y, the height, comes out of the page)")
    top.add_patch(plt.Rectangle((-4, -3), 8, 6, fill=False, ls="--", color="grey"))
    top.text(0, -3.6, "audience (towards −z)", ha="center", fontsize=11)
    arrow(top, (0, 0), (1.5, 0), "+x", "tab:red")
    arrow(top, (0, 0), (0, 1.5), "+z", "tab:blue")
    top.plot([0], [0], "ko")
    top.text(0.15, -0.35, "origin: on the floor", fontsize=9)
    # A dancer facing the audience: right hand at +x.
    pos = STANDING + np.array([-2.0, 0.0, 1.0])
    for a, b in BONES:
        pa, pb = pos[JOINT_INDEX[a]], pos[JOINT_INDEX[b]]
        top.plot([pa[0], pb[0]], [pa[2], pb[2]], color="k", lw=1)
    hr = pos[JOINT_INDEX["HandRight"]]
    top.text(hr[0] - 1.2, hr[2] + 0.35, "a dancer facing the audience:\nright hand towards +x", fontsize=9)
    # Two sensors with their own camera axes (+z out of the lens, x to the sensor's left).
    for sx, sz, yaw in ((-3.2, -2.4, 40), (3.2, -2.4, -40)):
        a = np.radians(yaw)
        zc = np.array([np.sin(a), np.cos(a)])  # the lens looks this way (stage x, z)
        xc = np.array([zc[1], -zc[0]])  # the sensor's left: y × z of its own axes
        top.plot([sx], [sz], "s", color="tab:green", ms=10)
        arrow(top, (sx, sz), tuple(0.9 * zc), "cam +z", "tab:green")
        arrow(top, (sx, sz), tuple(0.6 * xc), "cam +x", "tab:olive")
    top.set_xlim(-5, 5)
    top.set_ylim(-4, 4)
    top.set_aspect("equal")
    top.set_xlabel("stage x (m)")
    top.set_ylabel("stage z (m)")
    # From the audience: x across, y up; ADM-OSC's axes beside.
    front.set_title("From the audience: stage x, y and ADM-OSC")
    front.axhline(0, color="grey")
    pos = STANDING + np.array([0.0, 0.0, 0.0])
    for a, b in BONES:
        pa, pb = pos[JOINT_INDEX[a]], pos[JOINT_INDEX[b]]
        front.plot([pa[0], pb[0]], [pa[1], pb[1]], color="k", lw=1)
    arrow(front, (0, 0), (1.0, 0), "stage +x", "tab:red")
    arrow(front, (0, 0), (0, 1.0), "", "tab:purple")
    front.text(-1.5, 2.2, "stage +y (up, from the floor)", color="tab:purple", fontsize=10)
    front.text(
        1.0,
        1.1,
        "ADM-OSC (spatial view):\n  adm x = stage x\n  adm y = −stage z (front +)\n  adm z = stage y\n"
        "  each ÷ room_m, clipped to −1…1",
        fontsize=10,
        family="monospace",
    )
    front.set_xlim(-1.6, 3.6)
    front.set_ylim(-0.3, 2.4)
    front.set_aspect("equal")
    front.set_xlabel("stage x (m)")
    front.set_ylabel("stage y (m)")
    fig.tight_layout()
    fig.savefig(OUT, dpi=90)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
