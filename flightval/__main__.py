import sys

from flightval.cli import main

sys.exit(main())
