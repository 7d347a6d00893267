"""The default settings and the example scenarios, installed as the package data of
``fencing_avatar_config`` (see setup.py); in a checkout the files are read from here."""
