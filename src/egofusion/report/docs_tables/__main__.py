"""``python -m egofusion.report.docs_tables --write|--check``."""

import sys

from egofusion.report.docs_tables.check import main

sys.exit(main())
