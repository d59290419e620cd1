"""``python -m udf_lib.cli``: the ``udf`` command (``torchrun -m udf_lib.cli train ...``)."""
import sys

from . import main

sys.exit(main())
