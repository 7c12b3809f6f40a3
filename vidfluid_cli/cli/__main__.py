"""``python -m vidfluid_cli.cli`` runs the command line (same as the ``vidfluid`` script)."""
from .main import main

main()
