"""``python -m wbqp``: the ``wbqp`` command (:func:`wbqp.cli.main`)."""

import sys

from .cli import main

sys.exit(main())
