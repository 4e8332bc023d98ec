"""``python -m nmpc_gap`` is the ``nmpc-gap`` command."""

from .cli import main

raise SystemExit(main())
