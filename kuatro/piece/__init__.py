"""The composer's API: pieces as scores of sections, gestures and phrases.

A piece is a Python script that defines ``piece = Piece(...)``; ``kuatro perform SCRIPT`` (or a
registered name: ``kuatro perform liminal``) performs it. Everything a script needs comes from
one import::

    from kuatro.piece.api import *
    from kuatro.sim.choreography import Choreography, raise_hand

    left_hand_rises = above("HandLeft", "Head", hysteresis=0.15, name="left-hand-rises")
    piece = Piece(
        title="Minimal",
        phrases={"chord": phrase("G2+D3+B3*2")},
        sections=[Section("only", when(left_hand_rises, play("chord")))],
        choreography=Choreography([raise_hand("left", at=2.0)]),
    )

The composer's reference — every gesture, option, unit and default, the stage orientation and
the rule for movement-driven dynamics — is docs/pieces.md.

Modules:

- ``gestures``: a package of conditions over the fused skeletons (stage coordinates),
  vectorised over people, each with hysteresis, a refractory time and ``who`` (any, each, all,
  the k-th person); ``gestures.base.Gesture`` is the public base class of a piece's own
  gesture (override ``level``). ``zones``: ``Box`` and ``Cylinder``.
- ``score``: ``Piece``, ``Section``, ``Transition``, ``when`` (cues); ``play``: the ``Play``
  action; ``actions``: the other things a cue does (``hold``, ``loop``, ``stop``, ``fade``,
  ``enable``/``disable``, ``every``/``nth``, ``call`` with its ``Moment``).
- ``material``: chance drawn from the performance's seed (``one_of``, ``markov``, ``humanized``).
- ``sources`` and ``controls``: continuous mappings (``control``, ``follow``) from numbers read
  off the dancers each frame to CC, pitch bend, aftertouch, tempo, OSC, a phrase's dynamics or
  transposition; ``rehearsal``: the planned section starts behind ``in_section`` moves.
- ``loader``: scripts by name or path; every mistake is a ``PieceError`` "file:line: what".
- ``performance``: the loop (frames → gestures → sections → notes → views), deterministic
  under a virtual clock; ``Performance.subscribe`` follows its events. Its parts, by concern:
  ``sections`` (the section state machine and transitions), ``cues`` (firings made sound),
  ``schedule`` (sound events in time order, delivered to the views), ``byhand`` (cues fired by
  key) and ``near_misses`` (``--debug``), ``summary`` (the end in words), ``status`` (what the
  displays read), ``listeners``.
- ``live_edit``: ``--watch`` in the middle of a section; ``timeline``: ``--timeline``, the
  performance against its plan.
- ``events``: the JSON Lines events; ``display``: the live display, with ``stageview`` (stick
  figures and zones) and ``keys`` (cues and transitions by hand).

The piece package never imports the simulator: ``rehearsal`` reads a choreography through
protocols, and the choreography's moves reach ``from kuatro.piece.api import *`` through the
``kuatro.vocabulary`` entry point.
"""
