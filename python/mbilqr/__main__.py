"""``python -m mbilqr``: the command line."""

from mbilqr.cli import main

raise SystemExit(main())
