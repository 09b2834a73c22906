import sys

from blockgraph.cli.main import main

sys.exit(main())
