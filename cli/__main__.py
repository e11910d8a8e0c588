"""``python -m microbot``: the same app as the ``microbot`` command."""

from microbot.main import main

main()
