"""``python -m sotseq.cli``: the command line."""

import sys

from sotseq.cli.main import main

sys.exit(main())
