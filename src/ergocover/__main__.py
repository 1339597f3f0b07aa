"""``python -m ergocover``: the command line (see :mod:`ergocover._startup`)."""

from ergocover._startup import main

if __name__ == "__main__":
    main()
