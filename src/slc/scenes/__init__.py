"""Scenes: built-in names and files (Mitsuba XML, OBJ+MTL, glTF 2.0), loaded as ``mi.Scene``.

``load(arg, res)`` is the one entry point the commands use: ``arg`` is a built-in name (see
``BUILTINS``), a procedural scene ``zoo-<kind>-<seed>`` (``zoo.KINDS``) or a path. ``res`` (W, H) overrides the film size; None keeps the scene's own.
"""
import difflib
import os
from dataclasses import dataclass
from typing import Callable

from slc.backend import mi
from slc.errors import InputError
from slc.scenes import builtin, city, street, vpl_house, vpl_room, zoo


@dataclass(frozen=True)
class Builtin:
    description: str
    factory: Callable  # factory(res=(W, H)) -> Mitsuba scene dict
    default_res: tuple


BUILTINS = {
    "building-5k": Builtin("6x4-room building interior, ~5,000 ceiling triangle lights",
                           lambda res: builtin.building(5000, res), (640, 360)),
    "building-59k": Builtin("the same building, ~59,000 ceiling triangle lights",
                            lambda res: builtin.building(59000, res), (640, 360)),
    "room-5k": Builtin("compact 2 m room, ~5,000 lights covering its ceiling (culling helps least)",
                       lambda res: builtin.room(5000, res), (320, 320)),
    "street": Builtin("night avenue, 137 x 119 units, low buildings: 8,829 small lights, many in view (hard to cull)",
                      lambda res: street.scene(res), (192, 128)),
    "city": Builtin("street grid at night, 138 x 138 units, street canyons: 480 street lamps and ~7,000 lit windows",
                    lambda res: city.scene(res), (576, 384)),
    "dim-room": Builtin("closed 4 x 4 m room lit by one 1 m^2 ceiling quad (2 triangles): dark, few lights",
                        lambda res: builtin.dim_room(res), (320, 240)),
    "vpl-room": Builtin("indoor room lit by one spot light, colour bleeding (for slc vpl)",
                        lambda res: vpl_room.scene(res), (640, 384)),
    "vpl-house": Builtin("two furnished rooms lit by one spot light through a doorway (for slc vpl)",
                         lambda res: vpl_house.scene(res), (640, 384)),
    "vpl-room-glossy": Builtin("vpl-room with a glossy floor and rough metal boxes: glossy VPLs (for slc vpl)",
                               lambda res: vpl_room.scene(res, glossy=True), (640, 384)),
    "vpl-house-glossy": Builtin("vpl-house with a varnished floor and table, copper and chrome: glossy VPLs (for slc vpl)",
                                lambda res: vpl_house.scene(res, glossy=True), (640, 384)),
    "tiny": Builtin("1 m box with 48 ceiling lights, for tests", lambda res: builtin.tiny(res), (32, 32)),
}


def is_builtin(arg):
    return arg in BUILTINS or zoo.is_name(arg)


def unknown_scene_message(arg):
    close = difflib.get_close_matches(arg, list(BUILTINS), n=3, cutoff=0.4)
    hint = (f"; did you mean {', '.join(close)}?" if close else
            f"; built-in scenes: {', '.join(BUILTINS)}, zoo-<kind>-<seed> (kinds: {', '.join(zoo.KINDS)})")
    return f"no such scene file or built-in scene: {arg!r}{hint}"


def load(arg, res=None):
    """Built-in name or file path -> mi.Scene, with the film resized to ``res`` when given."""
    if arg in BUILTINS:
        b = BUILTINS[arg]
        return mi.load_dict(b.factory(res or b.default_res))
    if zoo.is_name(arg):
        return mi.load_dict(zoo.scene(arg, res))
    if not os.path.exists(arg):
        if arg.startswith(zoo.PREFIX):
            zoo.parse(arg)  # a malformed zoo name: its own message
        raise InputError(unknown_scene_message(arg))
    from slc.scenes import files
    return files.load_file(arg, res)
