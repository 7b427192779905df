"""`python -m pickfsm`: the same as the `pickfsm` command."""

from pickfsm.entry import main

main()
