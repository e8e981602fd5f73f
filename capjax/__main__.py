"""``python -m capjax ...``: the same as the ``capjax`` command."""

from capjax.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
