"""`python -m accplat`: the same command line as `accplat`."""

from .cli import main

if __name__ == "__main__":
    main()
