"""``python -m sshc_bench``."""

import sys

from sshc_bench.cli import main

sys.exit(main())
