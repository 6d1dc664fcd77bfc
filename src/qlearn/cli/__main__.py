"""`python -m qlearn.cli ...` runs the `qlearn` command."""

from qlearn.cli.app import main

main()
