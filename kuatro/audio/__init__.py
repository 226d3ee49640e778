"""Live sound: FluidSynth through its library (``kuatro.audio.fluid``), in stereo on an audio
driver or note by note into a real-time JACK mixer that spreads every note over the speakers of
a layout (``kuatro.audio.mixer``). The ``sound`` view (``plugins/views/sound.py``) plays a
piece's events through them; ``kuatro perform --sound`` hosts it (SPEC.md §11)."""
