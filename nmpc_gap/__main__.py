"""``python -m nmpc_gap`` is the ``nmpc-gap`` command."""

from nmpc_gap.commands.main import main

raise SystemExit(main())
