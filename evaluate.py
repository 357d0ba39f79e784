"""Re-evaluate a run: ``python evaluate.py run_dir=<a run folder>`` (``--help`` for more).

A shim for running from a checkout; the command is :mod:`topotorch.cli.evaluate`
(``topotorch-evaluate`` when installed).
"""

from topotorch.cli.evaluate import main

if __name__ == "__main__":
    main()
