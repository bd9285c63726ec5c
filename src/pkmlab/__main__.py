"""`python -m pkmlab`: the pkmlab command."""

from .cli import main

main()
