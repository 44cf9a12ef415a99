"""Room layouts of the embedded world: furniture, openables and the movable objects of each room.

Coordinates: world z-up, metres; a room spans x in [0, width], y in [0, depth], floor at z = 0.
``xy`` is the centre of an item's footprint (its axis-aligned box after ``yaw_deg``), ``z`` the
height of its lowest point. Objects have no fixed place: each episode puts them on surfaces.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Item:
    """A furniture or openable asset placed in a room (static; openables move only their joints)."""

    asset: str
    name: str
    xy: tuple[float, float]
    yaw_deg: float = 0.0
    z: float = 0.0
    #: objects may be placed on its top (the shelf's boards have no collision proxies: not one)
    surface: bool = True
    #: extra surface levels (heights, m, of free space just above a board), e.g. shelf boards
    levels: tuple[float, ...] = ()


@dataclass(frozen=True)
class Counter:
    """A kitchen counter built from a textured box (the packages ship no full-size counter)."""

    name: str
    xy: tuple[float, float]
    size: tuple[float, float, float]  # full extents x, y, z (m)
    top_texture: str = "white_marble_floor.png"
    side_texture: str = "table_light_wood.png"


@dataclass(frozen=True)
class RoomLayout:
    """One room: its extent, wall and floor textures (from the packages' ``textures/``), contents."""

    name: str
    description: str
    size: tuple[float, float]
    floor_texture: str
    wall_texture: str
    items: tuple[Item, ...]
    objects: tuple[str, ...]
    counters: tuple[Counter, ...] = field(default_factory=tuple)
    wall_height: float = 2.6


LAYOUTS: dict[str, RoomLayout] = {
    "livingroom": RoomLayout(
        name="livingroom",
        description="living room 6 x 5 m: oval table, low marble table, sideboard, book shelf, "
        "two 3-drawer dressers, plant, lamp; 18 objects",
        size=(6.0, 5.0),
        floor_texture="seamless_wood_planks_floor.png",
        wall_texture="cream-plaster.png",
        counters=(
            Counter(
                "sideboard",
                (3.7, 0.26),
                (2.0, 0.5, 0.75),
                "martin_novak_wood_table.png",
                "dark_floor_texture.png",
            ),
        ),
        items=(
            Item("living_room_table", "oval_table", (3.2, 4.35)),
            Item("short_coffee_table", "low_table", (2.8, 2.3), yaw_deg=90.0),
            Item("book_shelf", "book_shelf", (0.3, 3.4), yaw_deg=90.0, surface=False),
            Item("wooden_cabinet", "dresser_wood", (5.62, 2.2), yaw_deg=-90.0),
            Item("white_cabinet", "dresser_white", (1.2, 0.34), yaw_deg=180.0),
            Item("plant", "plant", (5.4, 4.4), surface=False),
            Item("floor_lamp", "floor_lamp", (5.4, 0.4), surface=False),
        ),
        objects=(
            "black_book",
            "yellow_book",
            "yellow_moka_pot",
            "porcelain_mug",
            "red_mug",
            "white_yellow_mug",
            "black_bowl",
            "white_bowl",
            "plate",
            "yellow_plate",
            "basket",
            "moka_pot",
            "wine_bottle",
            "white_bottle",
            "storage_box",
            "wooden_tray",
            "popcorn",
            "cookies",
        ),
    ),
    "kitchen": RoomLayout(
        name="kitchen",
        description="kitchen 5 x 4.5 m: two counters, microwave, dining table, 3-drawer dresser, "
        "plant; 18 groceries and dishes",
        size=(5.0, 4.5),
        floor_texture="gray_ceramic_tile.png",
        wall_texture="light_blue_wall.png",
        counters=(
            Counter("counter_back", (2.0, 4.2), (3.0, 0.6, 0.9)),
            Counter("counter_left", (0.3, 2.2), (0.6, 2.4, 0.9)),
        ),
        items=(
            Item("microwave", "microwave", (1.1, 4.22), z=0.9),
            Item("white_cabinet", "dresser_white", (4.62, 2.4), yaw_deg=-90.0),
            Item("living_room_table", "dining_table", (2.7, 1.7)),
            Item("plant", "plant", (4.4, 0.5), surface=False),
        ),
        objects=(
            "milk",
            "orange_juice",
            "ketchup",
            "bbq_sauce",
            "butter",
            "cookies",
            "cream_cheese",
            "alphabet_soup",
            "tomato_sauce",
            "macaroni",
            "salad_dressing",
            "chocolate_pudding",
            "red_bowl",
            "white_bowl",
            "plate",
            "frypan",
            "moka_pot",
            "ramekin",
        ),
    ),
    "study": RoomLayout(
        name="study",
        description="study 5 x 4.5 m: desk, book shelf, low table, two 3-drawer dressers, lamp; "
        "16 objects",
        size=(5.0, 4.5),
        floor_texture="rustic_floor.png",
        wall_texture="gray_plaster.png",
        items=(
            Item("desk", "desk", (0.85, 2.3)),
            Item("book_shelf", "book_shelf", (3.0, 4.2), surface=False),
            Item("short_coffee_table", "low_table", (3.0, 1.9)),
            Item("yellow_cabinet", "dresser_yellow", (4.62, 1.1), yaw_deg=-90.0),
            Item("wooden_cabinet", "dresser_wood", (4.62, 2.6), yaw_deg=-90.0),
            Item("floor_lamp", "floor_lamp", (4.5, 4.1), surface=False),
        ),
        objects=(
            "black_book",
            "yellow_book",
            "white_bowl",
            "desk_caddy",
            "libero_mug",
            "porcelain_mug",
            "white_yellow_mug",
            "storage_box",
            "wooden_tray",
            "wine_bottle",
            "white_bottle",
            "yellow_moka_pot",
            "red_bowl",
            "ramekin",
            "basket",
            "cream_cheese",
        ),
    ),
    "tiny": RoomLayout(
        name="tiny",
        description="test room 3 x 3 m: a low table and a 3-drawer dresser; 4 light objects "
        "(fast to build and render; for tests and CI)",
        size=(3.0, 3.0),
        floor_texture="light_floor.png",
        wall_texture="white_wall.png",
        items=(
            Item("short_coffee_table", "low_table", (1.5, 1.1), yaw_deg=90.0),
            Item("wooden_cabinet", "dresser_wood", (1.5, 2.66)),
        ),
        objects=("storage_box", "wooden_tray", "plate", "moka_pot"),
    ),
}
