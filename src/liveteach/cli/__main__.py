"""``python -m liveteach.cli``: the ``liveteach`` command."""
import sys

from liveteach.cli import main

sys.exit(main())
