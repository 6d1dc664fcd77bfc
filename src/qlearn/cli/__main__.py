"""`python -m qlearn.cli ...` runs the `qlearn` command."""

from qlearn.cli import main

main()
