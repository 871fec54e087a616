"""``python -m forge.cli``: the same as the ``forge`` command."""

from forge.cli import main

main()
