"""Sub-command groups of the ``skydock`` command line."""
