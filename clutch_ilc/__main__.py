import sys

from clutch_ilc.cli import main

sys.exit(main())
