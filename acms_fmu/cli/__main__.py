"""``python -m acms_fmu.cli``: the ``acms`` command."""

import sys

from . import main

sys.exit(main())
