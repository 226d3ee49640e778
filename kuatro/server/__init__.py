"""Running the fusion core: ``server`` (``FusionServer``, the core behind UDP), ``intake`` (the
server's cheap input path), ``stepping`` (when a live loop steps), ``trust`` (SPEC §9: the key,
ids kept across restarts), ``pipeline`` (in-process sensors into the core, no sockets) and
``installation`` (the installation file that ``kuatro server`` and ``kuatro perform`` read)."""
