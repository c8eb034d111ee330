"""Sub-commands of ``juggler``: each module here is one (see :mod:`juggler_bringup.cli`)."""
