"""``python -m afmfit.cli ...`` runs the command line, as ``afmfit ...`` does."""

from afmfit.cli import main

if __name__ == "__main__":
    main(prog_name="afmfit")
