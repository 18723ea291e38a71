"""``python -m skpbd``: the end-to-end demonstration (see :mod:`skpbd._tp_demo`)."""

from ._tp_demo import main

if __name__ == "__main__":
    raise SystemExit(main())
