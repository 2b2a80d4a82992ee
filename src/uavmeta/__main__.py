"""``python -m uavmeta`` runs the command line."""

from uavmeta.cli._entry import main

main()
