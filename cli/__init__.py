"""The ``mvpose`` command line: thin click commands over the :mod:`mvpose` library."""
