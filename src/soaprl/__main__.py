"""`python -m soaprl` runs the command-line interface."""

from soaprl.cli import main

main()
