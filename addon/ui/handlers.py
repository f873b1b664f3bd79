"""Blender handlers of the extension, kept in one registry and removed together.

Three kinds of entries, all listed by ``added()`` and taken off by ``remove_all()``:
- application handlers: ``add(kind, function)`` puts a function on ``bpy.app.handlers.<kind>``
  (persistent, so it survives file loads);
- draw handlers: ``add_draw(function)`` on ``SpaceView3D`` (``'WINDOW'``, ``'POST_VIEW'``);
- timers: ``add_timer(function, seconds)`` through ``bpy.app.timers``.

``load_pre`` callbacks are not put on Blender's list one by one: the registry owns one
permanent ``load_pre`` handler (from ``register`` to ``unregister``) that calls them, then frees
the GPU backend. Blender walks its handler list by index, so a handler that removed itself
while running (a preview stopping on file load) would make Blender skip the next one; callbacks
of the registry's own handler may remove themselves safely.
"""

import bpy

_added = []  # (kind, function or draw handle)
_load_pre = []  # callbacks run by _on_load_pre
DRAW = "draw"
TIMER = "timer"


def add(kind, function):
    """Append ``function`` to ``bpy.app.handlers.<kind>`` once (``load_pre``: to the registry's own
    handler); returns it."""
    if kind == "load_pre":
        if function not in _load_pre:
            _load_pre.append(function)
            _added.append((kind, function))
        return function
    handlers = getattr(bpy.app.handlers, kind)
    function = bpy.app.handlers.persistent(function)
    if function not in handlers:
        handlers.append(function)
        _added.append((kind, function))
    return function


def add_draw(function, args=()):
    """``function(*args)`` drawn in every 3D viewport after the scene (``'WINDOW'``, ``'POST_VIEW'``);
    returns the handle."""
    handle = bpy.types.SpaceView3D.draw_handler_add(function, tuple(args), "WINDOW", "POST_VIEW")
    _added.append((DRAW, handle))
    return handle


def add_timer(function, seconds):
    """Run ``function`` after ``seconds`` (again after the seconds it returns, until it returns
    None); a timer already pending is left as it is."""
    if not bpy.app.timers.is_registered(function):
        bpy.app.timers.register(function, first_interval=float(seconds))
    if (TIMER, function) not in _added:
        _added.append((TIMER, function))
    return function


def remove(kind, function):
    """Take one entry off (``function``: the draw handle for ``draw``); absent entries are fine."""
    if kind == "load_pre":
        while function in _load_pre:
            _load_pre.remove(function)
    elif kind == DRAW:
        if (DRAW, function) in _added:
            bpy.types.SpaceView3D.draw_handler_remove(function, "WINDOW")
    elif kind == TIMER:
        if bpy.app.timers.is_registered(function):
            bpy.app.timers.unregister(function)
    else:
        handlers = getattr(bpy.app.handlers, kind)
        while function in handlers:
            handlers.remove(function)
    while (kind, function) in _added:
        _added.remove((kind, function))


def remove_all(entries=None):
    """Take off ``entries`` ((kind, function) pairs, as ``added`` lists them), or every entry."""
    for kind, function in list(_added if entries is None else entries):
        remove(kind, function)


def added():
    """(kind, function or handle) pairs currently registered by the extension (timers that have
    already fired are dropped)."""
    for kind, function in list(_added):
        if kind == TIMER and not bpy.app.timers.is_registered(function):
            _added.remove((kind, function))
    return list(_added)


def blender_lists():
    """The functions of the extension's registry found on Blender's own handler lists, by kind
    (the registry's permanent ``load_pre`` handler included): what a test counts."""
    found = {}
    for kind in dir(bpy.app.handlers):
        handlers = getattr(bpy.app.handlers, kind)
        if isinstance(handlers, list):
            mine = [f for f in handlers if f is _on_load_pre or (kind, f) in _added]
            if mine:
                found[kind] = mine
    return found


@bpy.app.handlers.persistent
def _on_load_pre(*args):
    for function in list(_load_pre):
        function(*args)
    _free_gpu()


def _free_gpu(*_args):
    from .. import gpu_backend

    gpu_backend.free()


def register():
    if _on_load_pre not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_on_load_pre)


def unregister():
    remove_all()
    while _on_load_pre in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_on_load_pre)
    _free_gpu()
