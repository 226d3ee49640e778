"""The fusion core: every sensor's skeletons in, one skeleton per person out, with no sockets.

``core`` (``FusionCore``: the step), ``tracks`` (``TrackTable``: each track's newest skeleton),
``identity`` (one id per person across sensors), ``fuse`` (the fusion of a person's views),
``compiled`` (the step compiled with Numba), ``smoothing`` (the optional One Euro filter)."""
