from ergocover.cli import main

main()
