"""Helpers every layer uses: ``atomic`` (files renamed into place), ``yamlfile`` (safe YAML),
``validate`` (checks of what users give), ``options`` (plugin options from mappings) and
``config`` (the installation file)."""
