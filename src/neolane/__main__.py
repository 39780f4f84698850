"""`python -m neolane`: the `neolane` command."""

from neolane.cli import main

raise SystemExit(main())
