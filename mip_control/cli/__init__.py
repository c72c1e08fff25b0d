"""The ``mip`` commands: argument parsing and printing, above the libraries."""
