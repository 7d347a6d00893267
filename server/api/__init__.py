"""The Avatar's routers, one per concern, all under ``/v1``."""
