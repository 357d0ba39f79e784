"""The package list, which pyproject.toml cannot state: every package under topotorch/
(found, so a new one ships without an edit here) and the repository's top-level conf/,
shipped as the package data topotorch.conf (pyproject.toml maps its folder)."""

from setuptools import find_packages, setup

setup(packages=[*find_packages(include=["topotorch*"]), "topotorch.conf"])
