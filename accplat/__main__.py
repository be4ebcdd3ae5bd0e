"""`python -m accplat`: the same command line as `accplat`."""

from .cli import app

if __name__ == "__main__":
    app(prog_name="accplat")
