"""Helpers every layer uses, importing none of the layers: ``atomic`` (files renamed into place),
``yamlfile`` (safe YAML), ``validate`` (checks of what users give), ``options`` (plugin options
from mappings) and ``logs`` (the run's log, stamped and rotated)."""
