from semvol_cli.cli import main

main()
