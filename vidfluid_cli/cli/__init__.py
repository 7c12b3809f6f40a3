"""The ``vidfluid`` command line: one thin click command per module, shared options once."""
