"""``python -m encounters.cli``: the ``visafe-sim`` console script."""

from encounters.cli import main

raise SystemExit(main())
