from vqbet_cli.cli.app import main

# Guarded: a spawned child process (the deploy recording's writer) imports this module too.
if __name__ == "__main__":
    main()
