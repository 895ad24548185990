"""`python -m cli` runs the shape-transfer command line."""
import sys

from cli import main

sys.exit(main())
