import sys

from genhoi_core.cli import main

sys.exit(main())
