"""``python -m xraypack`` is the ``xraypack`` command."""

from .cli import main

raise SystemExit(main())
