"""``python -m egofusion.bench``: the same as ``egofusion-bench``."""

import sys

from egofusion.bench.cli import main

sys.exit(main())
