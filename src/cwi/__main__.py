"""`python -m cwi` (what `torchrun -m cwi` runs): the `cwi` command line."""

import sys

from cwi.cli import main

if __name__ == "__main__":
  sys.exit(main())
