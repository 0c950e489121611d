import sys

from hairpin_watch.cli import main

sys.exit(main())
