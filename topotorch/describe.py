"""``python -m topotorch.describe``: see :mod:`topotorch.cli.describe`."""

if __name__ == "__main__":
    from topotorch.cli.describe import main

    main()
