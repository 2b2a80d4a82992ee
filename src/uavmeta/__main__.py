"""``python -m uavmeta`` runs the command line."""

from uavmeta.cli import app

app()
