"""``python -m emodiffusion.cli``: the same as the ``emodiffusion`` command."""

from emodiffusion.cli import main

main()
