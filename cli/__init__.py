"""certinit command line interface (installed as the ``certinit_cli`` package)."""
