"""``python -m sshc``: the ``sshc`` command line."""

from sshc.cli.main import main

if __name__ == "__main__":
    raise SystemExit(main())
