"""`python -m soaprl` runs the command-line interface."""

from soaprl.cli.main import main

main()
