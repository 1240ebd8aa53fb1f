"""Built-in controllers: every module here lists its classes in ``CONTROLLERS``."""
