"""`python -m mjvault`: the command-line interface."""

from mjvault.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
