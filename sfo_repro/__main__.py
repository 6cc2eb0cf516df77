import sys

from sfo_repro.cli import main

sys.exit(main())
