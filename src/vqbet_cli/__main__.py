from vqbet_cli.cli.app import main

main()
