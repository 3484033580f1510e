"""Thin entry point so that `python train.py ...` works from a checkout (see egofusion.train)."""

from egofusion.train import main

if __name__ == "__main__":
    main()
