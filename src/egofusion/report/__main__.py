"""``python -m egofusion.report DIR``, the same as ``egofusion-report DIR``."""

import sys

from egofusion.report.cli import main

sys.exit(main())
