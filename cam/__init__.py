"""Planning on top of :mod:`geometry`: seeding, fitting, ordering, G-code, metrics, CLI."""
