"""One module per subcommand; each exposes ``register(subparsers, common)``.

Keep imports at the top of these modules light (argparse, our config): the
heavy ones belong inside the function a command runs.
"""
