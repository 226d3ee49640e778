"""Lights: DMX over the network, Art-Net 4 (``artnet``) and E1.31 sACN (``sacn``), fed by the
installation's ``mappings:`` (SPEC.md §12)."""
