"""Thin entry point so that `python eval.py ckpt_path=...` works from a checkout (see egofusion.eval)."""

from egofusion.eval import main

if __name__ == "__main__":
    main()
