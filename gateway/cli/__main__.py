"""``python -m gateway.cli``: the same as the ``crane-gateway`` console script."""

import sys

from gateway.cli import main

sys.exit(main())
