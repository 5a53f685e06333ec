"""``python -m drsc_rt ...``: the same command as ``drsc ...`` (drsc_rt.cli), for where the script is not on PATH."""

import sys

from drsc_rt.cli import main

sys.exit(main())
