import sys

from uqdrill.cli import main

sys.exit(main())
