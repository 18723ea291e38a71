"""``python -m skpbd``: the end-to-end demonstration (see :mod:`skpbd._demo`)."""

from ._demo import main

if __name__ == "__main__":
    raise SystemExit(main())
