"""The typer shell: one module per subcommand. Only this package imports typer."""
