"""Command modules of the ``drumctl`` CLI; each has ``register(subparsers)``."""
