"""Running the fusion core: ``server`` (``FusionServer``, the core behind UDP), ``intake`` (the
server's cheap input path), ``stepping`` (when a live loop steps), ``trust`` (SPEC §9: the key,
hosts, ids kept across restarts) and ``pipeline`` (in-process sensors into the core, no sockets)."""
