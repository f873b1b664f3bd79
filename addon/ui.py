"""Sidebar panel."""

_classes = ()


def register():
    pass


def unregister():
    pass
