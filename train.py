"""Train and evaluate: ``python train.py highlevel=vomp lowlevel=gmm`` (``--help`` for more).

A shim for running from a checkout; the command is :mod:`topotorch.cli.train`
(``topotorch-train`` when installed).
"""

from topotorch.cli.train import main

if __name__ == "__main__":
    main()
