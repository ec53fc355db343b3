"""``python -m emodiffusion.train STAGE --config FILE`` (what torchrun runs for DDP)."""

from emodiffusion.train.cli import main

main()
