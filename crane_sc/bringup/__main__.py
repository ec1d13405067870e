import sys

from .graph import main

sys.exit(main())
