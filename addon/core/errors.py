"""The one exception type the core raises for bad input."""


class CausticInputError(ValueError):
    """Bad scene input; the message names the object and the problem.

    ``object_name`` is the Blender object concerned (or ``None`` for the scene).
    """

    def __init__(self, message, object_name=None):
        super().__init__(f"{object_name}: {message}" if object_name else message)
        self.object_name = object_name
        self.message = message  # without the object's name
