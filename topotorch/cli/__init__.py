"""The command-line entry points; each is a thin wrapper over a library function."""
