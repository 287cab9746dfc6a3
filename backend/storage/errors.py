"""Storage errors, each with a message fit to show a user as it is."""


class StorageError(Exception):
    """A storage operation failed."""


class DatabaseUnavailable(StorageError):
    """The database URL is malformed, names an unknown backend, or cannot be opened."""


class RunNotFound(StorageError, LookupError):
    """No run has the given id."""

    def __init__(self, run_id: int):
        super().__init__(f"no run with id {run_id}")
        self.run_id = run_id


class PresetNameTaken(StorageError):
    """A controller preset of that name exists already (names are unique)."""

    def __init__(self, name: str):
        super().__init__(f"a controller preset named {name!r} already exists")
        self.name = name
