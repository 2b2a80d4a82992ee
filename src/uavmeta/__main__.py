"""``python -m uavmeta`` runs the command line."""

from uavmeta._entry import main

main()
