"""Property groups on Scene and Object (filled in by the bake work)."""

_classes = ()


def register():
    pass


def unregister():
    pass
