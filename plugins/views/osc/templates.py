"""User-defined OSC messages for the ``osc`` view, like NI mate's tags: the installation file
says which address and arguments a patch wants, with explicit type tags.

```yaml
views:
  - osc:
      host: 127.0.0.1
      port: 9000
      templates:
        - "/{user}/{joint}/xyz {x:f} {y:f} {z:f}"        # one message per reported joint
        - "/dancer{index}/hand/{hand} {state:s} {y:f}"   # one per hand
        - "/people/{user} {x:f} {y:f} {z:f} {t:f}"       # one per person (SpineBase)
```

A template is an address, then its arguments separated by spaces, each ``{value:tag}``.

Address placeholders: ``{user}`` (the person's id), ``{index}`` (1, 2, ... in order of arrival,
a slot kept until the person is lost), ``{joint}`` (the Kinect v2 joint name: one message per
reported joint), ``{hand}`` (``left``/``right``: one message per hand). A template without
``{joint}`` or ``{hand}`` sends one message per person, about their SpineBase.

Argument values and the type tags they take:
``x`` ``y`` ``z`` ``confidence`` and ``t`` (the frame's time, seconds): ``f``;
``user`` ``index``: ``i``, ``f`` or ``s``; ``joint``, ``hand``: ``s``;
``state`` (hand templates): ``s`` (open, closed, lasso, unknown), or ``i``/``f`` (0…3 in that
order of SPEC.md §1: unknown, open, closed, lasso).

Every template goes out every frame for every person (hand states too); a joint that no sensor
reports is left out of ``{joint}`` templates.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kuatro.plugins.views.osc.presets import Preset
from kuatro.plugins.views.osc.table import INT, Arg, Message
from kuatro.scene import SceneFrame
from kuatro.skeleton import HAND_STATE_NAMES, HANDS, JOINT_INDEX, JOINTS, N_JOINTS

ADDRESS_PLACEHOLDERS = ("user", "index", "joint", "hand")
#: each argument value and the type tags it may be sent as
VALUE_TAGS: dict[str, str] = {
    "x": "f",
    "y": "f",
    "z": "f",
    "confidence": "f",
    "t": "f",
    "user": "ifs",
    "index": "ifs",
    "joint": "s",
    "hand": "s",
    "state": "sif",
}
_PLACEHOLDER = re.compile(r"\{([^{}]*)\}")
_ARG = re.compile(r"^\{([A-Za-z_]+):([A-Za-z]+)\}$")

# Slots of the per-person float vector: 25 × xyz, 25 confidences, t. The int vector holds the
# two hand states.
_CONF, _T = 3 * N_JOINTS, 4 * N_JOINTS


class TemplateError(ValueError):
    """A template that cannot be sent; the message names the template and what is wrong."""


@dataclass(frozen=True)
class Template:
    text: str
    address: str
    kind: str  # "joint", "hand" or "person"
    args: tuple[tuple[str, str], ...]  # (value, tag)


def _did_you_mean(word: str, choices: Sequence[str]) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {{{close[0]}}}?)" if close else ""


def parse_template(text: str, where: str = "template") -> Template:
    """Check one template; raises ``TemplateError`` naming ``where`` and the problem."""
    if not isinstance(text, str) or not text.strip():
        raise TemplateError(f"{where}: expected text like '/{{user}}/{{joint}} {{x:f}} {{y:f}} {{z:f}}', got {text!r}")
    address, *tokens = text.split()
    if not address.startswith("/"):
        raise TemplateError(f"{where} {text!r}: the address must start with '/'")
    names = _PLACEHOLDER.findall(address)
    if address.count("{") != len(names) or address.count("}") != len(names):
        raise TemplateError(f"{where} {text!r}: unbalanced braces in the address")
    for name in names:
        if name not in ADDRESS_PLACEHOLDERS:
            known = ", ".join("{" + p + "}" for p in ADDRESS_PLACEHOLDERS)
            raise TemplateError(
                f"{where} {text!r}: unknown placeholder {{{name}}} in the address"
                f"{_did_you_mean(name, ADDRESS_PLACEHOLDERS)}; known: {known}"
            )
    if "joint" in names and "hand" in names:
        raise TemplateError(f"{where} {text!r}: an address has {{joint}} or {{hand}}, not both")
    kind = "joint" if "joint" in names else "hand" if "hand" in names else "person"
    args = []
    for token in tokens:
        m = _ARG.match(token)
        if not m:
            raise TemplateError(f"{where} {text!r}: argument {token!r} is not {{value:tag}}, e.g. {{x:f}}")
        value, tag = m.groups()
        if value not in VALUE_TAGS:
            raise TemplateError(
                f"{where} {text!r}: unknown value {{{value}}}{_did_you_mean(value, list(VALUE_TAGS))}; "
                f"known: {', '.join(VALUE_TAGS)}"
            )
        if len(tag) != 1 or tag not in VALUE_TAGS[value]:
            raise TemplateError(
                f"{where} {text!r}: {value} cannot be sent as type tag {tag!r}; use {' or '.join(VALUE_TAGS[value])}"
            )
        if value == "joint" and kind != "joint":
            raise TemplateError(f"{where} {text!r}: {{joint:s}} needs {{joint}} in the address")
        if value in ("hand", "state") and kind != "hand":
            raise TemplateError(f"{where} {text!r}: {{{value}:{tag}}} needs {{hand}} in the address")
        args.append((value, tag))
    return Template(text, address, kind, tuple(args))


def parse_templates(texts: Sequence[str], where: str = "templates") -> list[Template]:
    if isinstance(texts, str) or not isinstance(texts, (list, tuple)):
        raise TemplateError(f"{where}: expected a list of templates, got {texts!r}")
    return [parse_template(t, f"{where}[{i}]") for i, t in enumerate(texts)]


def _message(tpl: Template, pid: int, index: int, joint: int, hand: int) -> Message:
    fields = {"user": str(pid), "index": str(index), "joint": JOINTS[joint], "hand": HANDS[hand] if hand >= 0 else ""}
    address = _PLACEHOLDER.sub(lambda m: fields[m.group(1)], tpl.address)
    args = []
    for value, tag in tpl.args:
        if value in ("x", "y", "z"):
            args.append(Arg(tag, slot=3 * joint + "xyz".index(value)))
        elif value == "confidence":
            args.append(Arg(tag, slot=_CONF + joint))
        elif value == "t":
            args.append(Arg(tag, slot=_T))
        elif value in ("user", "index"):
            number = pid if value == "user" else index
            args.append(Arg(tag, value=str(number) if tag == "s" else number))
        elif value == "joint":
            args.append(Arg("s", value=JOINTS[joint]))
        elif value == "hand":
            args.append(Arg("s", value=HANDS[hand]))
        else:  # state
            if tag == "s":
                args.append(Arg("s", slot=hand, options=HAND_STATE_NAMES))
            else:
                args.append(Arg(tag, slot=hand, source=INT))
    return Message(address, tuple(args))


class Templates(Preset):
    """Sends the user's templates; see the module docstring."""

    name = "templates"
    _HAND_JOINTS = (JOINT_INDEX["HandLeft"], JOINT_INDEX["HandRight"])

    def __init__(self, templates: Sequence[Template]) -> None:
        super().__init__()
        self.templates = list(templates)
        # Which joint each message of a person's table is about (-1: the person, always sent).
        rows: list[int] = []
        for tpl in self.templates:
            if tpl.kind == "joint":
                rows.extend(range(N_JOINTS))
            else:
                rows.extend([-1] * (2 if tpl.kind == "hand" else 1))
        self._rows = np.array(rows, dtype=np.intp)

    def messages(self, pid: int, index: int) -> list[Message]:
        out = []
        for tpl in self.templates:
            if tpl.kind == "joint":
                out.extend(_message(tpl, pid, index, j, -1) for j in range(N_JOINTS))
            elif tpl.kind == "hand":
                out.extend(_message(tpl, pid, index, self._HAND_JOINTS[h], h) for h in range(2))
            else:
                out.append(_message(tpl, pid, index, JOINT_INDEX["SpineBase"], -1))
        return out

    def _encode(self, frame: SceneFrame) -> list[bytes]:
        if not len(frame):
            return []
        n = len(frame)
        reported = np.isfinite(frame.positions).all(axis=-1)  # (n, 25)
        ids = frame.user_ids.tolist()
        slot = self.arrivals.slot
        table = self._people(ids, lambda pid: self.messages(pid, slot[pid]), _T + 1, 2)  # type: ignore[arg-type]
        floats = np.concatenate([frame.positions.reshape(n, -1), frame.confidence, np.full((n, 1), frame.t)], axis=1)
        ints = frame.hands.astype(np.int64)
        send = np.where(self._rows >= 0, reported[:, np.maximum(self._rows, 0)], True)  # (n, messages)
        return table.datagrams(floats.reshape(-1), ints.reshape(-1), send=send.reshape(-1))
