"""Terrain files with a [topography] and [[boulders]]: keys and their ranges, and bad maps
and meshes as one-line ConfigErrors naming the file and the field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from regolith_sim.cli import main as cli_main
from regolith_sim.config.case import parse_case
from regolith_sim.config.errors import ConfigError
from regolith_sim.config.terrain import load_terrain
from regolith_sim.touchdown.placement import lander_model_for_case, placement_for_case
from regolith_sim.touchdown.soil_block import build_soil_block
from regolith_sim.touchdown.surface import terrain_surface


def write(d: Path, name: str, body: str) -> Path:
    p = d / name
    p.write_text(body)
    return p


def one_line(exc: ConfigError, *words: str) -> str:
    msg = str(exc)
    assert "\n" not in msg and "Traceback" not in msg
    for w in words:
        assert w in msg, (w, msg)
    return msg


def surface_error(path: Path) -> str:
    with pytest.raises(ConfigError) as e:
        terrain_surface(load_terrain(path), source=str(path))
    return str(e.value)


FREE = '[[boulders]]\nshape = "sphere"\ndiameter = 0.3\nposition = [0.0, 0.0]\nfixed = false\n'
MAP = '[topography]\nkind = "height_map"\nfile = "h.npy"\nspacing = 0.1\n'


def test_topography_keys_and_files(tmp_path):
    np.save(tmp_path / "h.npy", np.zeros((5, 7), np.float32))
    t = load_terrain(write(tmp_path, "t.toml", 'kind = "terrain"\n' + MAP))
    assert Path(t.topography.file) == (tmp_path / "h.npy").resolve() and t.has_surface
    surf = terrain_surface(t)
    assert surf.heights.shape == (7, 5)  # columns along x, rows along y
    assert surf.bounds() == pytest.approx((-0.3, 0.3, -0.2, 0.2))  # centred on 0 by default
    cases = [
        ('[topography]\nkind = "height_map"\nfile = "h.npy"\n', "topography", "needs its node spacing"),
        ('[topography]\nkind = "height_map"\nfile = "h.png"\nspacing = 0.1\n', "topography", "no height-map format"),
        ('[topography]\nkind = "mesh"\nfile = "h.npy"\n', "topography", "no mesh format"),
        ('[topography]\nkind = "height_map"\nfile = "nope.npy"\nspacing = 0.1\n', "topography.file", "not found"),
        (MAP.replace("0.1", "-1.0"), "topography.spacing", "out of range"),
        (MAP + 'offset = [1.0, 0.0, 0.0]\n', "topography", "applies to a mesh"),
        (FREE + 'embedment = 0.05\n', "boulders[0]", "a free boulder rests on the ground"),
        (FREE + 'density = 50.0\n', "boulders[0]", "density: 50.0 kg/m^3 is out of range (allowed: 100 <= density"),
        (FREE + 'mass = 0.0\n', "boulders[0]", "mass: 0.0 kg is out of range"),
        (FREE + 'mass = 10.0\ndensity = 2700.0\n', "boulders[0]", "density or mass, not both"),
        (FREE.replace("false", "true") + 'mass = 10.0\n', "boulders[0]", "mass: applies to a free boulder"),
        ('[[boulders]]\nshape = "sphere"\nposition = [0.0, 0.0]\n', "boulders[0]", "needs its diameter"),
        ('[[boulders]]\nshape = "sphere"\ndiameter = 0.3\nembedment = 0.3\nposition = [0.0, 0.0]\n', "boulders[0]",
         "buries the sphere"),
        ('[[boulders]]\nshape = "mesh"\nposition = [0.0, 0.0]\n', "boulders[0]", "needs its file"),
    ]
    for body, field, words in cases:
        with pytest.raises(ConfigError) as e:
            load_terrain(write(tmp_path, "bad.toml", 'kind = "terrain"\n' + body))
        one_line(e.value, "bad.toml", field, words)


def test_nan_heights_and_small_maps(tmp_path):
    h = np.zeros((20, 20))
    h[3, 5] = np.nan
    h[7, 1] = np.nan
    np.save(tmp_path / "h.npy", h)
    msg = surface_error(write(tmp_path, "t.toml", 'kind = "terrain"\n' + MAP))
    assert "t.toml: topography.file: h.npy: 2 NaN or infinite heights, the first at row 3, column 5" in msg
    np.savetxt(tmp_path / "one.csv", np.zeros((1, 4)), delimiter=",")
    msg = surface_error(write(tmp_path, "t1.toml", 'kind = "terrain"\n' + MAP.replace("h.npy", "one.csv")))
    assert "at least 2 x 2" in msg
    # a map smaller than the lander's footprint (cel_study: pads at 1.2 m from its axis)
    np.savetxt(tmp_path / "small.csv", np.zeros((21, 21)), delimiter=",")
    t = write(tmp_path, "small.toml", 'kind = "terrain"\n' + MAP.replace("h.npy", "small.csv"))
    case = parse_case({"kind": "case", "name": "c", "lander": "cel_study", "touchdown": {"vertical_speed": 2.0},
                       "terrain": {"kind": "rigid", "terrain": str(t)}}, source=str(tmp_path / "case.toml"))
    with pytest.raises(ConfigError) as e:
        placement_for_case(case, lander_model_for_case(case))
    one_line(e.value, "case.toml: touchdown.position_x: the map of small.toml covers x -1..1 m",
             "the footprint of cel_study at (0, 0) m needs x -1.35..1.35 m")
    with pytest.raises(ConfigError) as e:
        parse_case({"kind": "case", "name": "c", "lander": "cel_study", "touchdown": {"vertical_speed": 2.0},
                    "terrain": {"kind": "rigid", "terrain": str(t), "ground_offsets": [0.0] * 4}}, source="c.toml")
    one_line(e.value, "ground_offsets or terrain, not both")


def test_bad_meshes(tmp_path):
    plane = trimesh.creation.box(extents=(4.0, 4.0, 0.2))
    plane.export(tmp_path / "box.stl")
    # non-manifold: a third triangle on the edge of two
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.5, 1.0]], float)
    f = np.array([[0, 1, 2], [1, 3, 2], [1, 2, 4]])
    trimesh.Trimesh(v, f, process=False).export(tmp_path / "fin.obj")
    msg = surface_error(write(tmp_path, "t.toml", 'kind = "terrain"\n[topography]\nkind = "mesh"\nfile = "fin.obj"\n'))
    one_line(ConfigError(msg), "topography.file", "1 non-manifold edges (shared by more than two faces)")
    # wrong units: a 12 m terrain mesh written in mm and read as m
    ground = trimesh.Trimesh(np.array([[-6, -6, 0], [6, -6, 0], [6, 6, 0], [-6, 6, 0]], float) * 1000.0,
                             np.array([[0, 1, 2], [0, 2, 3]]))
    ground.export(tmp_path / "mm.ply")
    msg = surface_error(write(tmp_path, "u.toml", 'kind = "terrain"\n[topography]\nkind = "mesh"\nfile = "mm.ply"\n'))
    one_line(ConfigError(msg), "topography.units", "the mesh spans 1.2e+04 x 1.2e+04", 'check units = "m"')
    ok = write(tmp_path, "ok.toml", 'kind = "terrain"\n[topography]\nkind = "mesh"\nfile = "mm.ply"\nunits = "mm"\n'
                                    'spacing = 0.25\n')
    assert terrain_surface(load_terrain(ok)).bounds() == pytest.approx((-6, 6, -6, 6), abs=1e-4)
    # a hole in the ground mesh
    holed = trimesh.creation.box(extents=(4.0, 4.0, 0.2))
    top = holed.faces[holed.face_normals[:, 2] > 0.5]
    trimesh.Trimesh(holed.vertices, top[:1]).export(tmp_path / "half.obj")
    msg = surface_error(write(tmp_path, "h.toml", 'kind = "terrain"\n[topography]\nkind = "mesh"\nfile = "half.obj"\n'))
    one_line(ConfigError(msg), "uncovered")
    # boulders: a 30 cm rock written in mm read as m, an open rock
    rock = trimesh.creation.icosphere(subdivisions=1, radius=150.0)
    rock.export(tmp_path / "rock.stl")
    b = '[[boulders]]\nshape = "mesh"\nfile = "rock.stl"\nposition = [0.0, 0.0]\n'
    msg = surface_error(write(tmp_path, "b.toml", 'kind = "terrain"\n' + b))
    one_line(ConfigError(msg), "boulders[0].units", "300 m across", "check units")
    t = load_terrain(write(tmp_path, "b2.toml", 'kind = "terrain"\n' + b + 'units = "mm"\n'))
    surf = terrain_surface(t)
    d, _ = surf.distance([[0.0, 0.0, 0.5]])
    assert d[0] == pytest.approx(0.5 - 0.3, abs=0.01)  # its top 0.30 m above the ground (facets: 1 cm)
    trimesh.Trimesh(rock.vertices, rock.faces[:-3]).export(tmp_path / "open.stl")
    msg = surface_error(write(tmp_path, "b3.toml", 'kind = "terrain"\n' + b.replace("rock.stl", "open.stl")
                              + 'units = "mm"\n'))
    one_line(ConfigError(msg), "boulders[0].file", "not a closed mesh")


def test_soil_block_needs_the_map_and_the_depth(tmp_path):
    np.save(tmp_path / "h.npy", np.full((21, 21), -0.5, np.float32))
    body = MAP + 'size = [2.0, 2.0]\ndepth = 0.6\ncell_size = 0.2\nsoil = "soil1"\n'
    t = load_terrain(write(tmp_path, "t.toml", 'kind = "terrain"\n' + body.replace("[topography]", "").replace(
        'kind = "height_map"\nfile = "h.npy"\nspacing = 0.1\n', "") + MAP))
    with pytest.raises(ConfigError) as e:
        build_soil_block(t)
    one_line(e.value, "t.toml: depth: the ground reaches down to -0.5 m", "allowed: depth > 0.7 m")
    t2 = t.with_overrides(size=(4.0, 4.0), depth=1.0)
    with pytest.raises(ConfigError) as e:
        build_soil_block(t2)
    one_line(e.value, "t.toml: size: the map of t.toml covers x -1..1 m", "the soil block (4 x 4 m)")


def test_cli_prints_one_line(tmp_path, capsys):
    h = np.zeros((30, 30))
    h[0, 0] = np.inf
    np.save(tmp_path / "h.npy", h)
    t = write(tmp_path, "t.toml", 'kind = "terrain"\n' + MAP)
    c = write(tmp_path, "c.toml", f'kind = "case"\nname = "c"\nlander = "cel_study"\n[touchdown]\nvertical_speed = 2.0\n'
                                  f'[terrain]\nkind = "rigid"\nterrain = "{t.name}"\n')
    for argv in (["run", str(c), "--out", str(tmp_path / "out"), "--no-progress"], ["check", str(c)], ["check", str(t)]):
        assert cli_main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "topography.file: h.npy: 1 NaN or infinite heights, the first at row 0, column 0" \
            in err[0], (argv, err)


def test_free_boulders_on_rigid_ground_only(tmp_path):
    body = 'size = [2.0, 2.0]\ndepth = 0.6\ncell_size = 0.2\nsoil = "soil1"\n' + FREE + 'density = 3000.0\n'
    path = write(tmp_path, "free.toml", 'kind = "terrain"\n' + body)
    t = load_terrain(path)
    surf = terrain_surface(t, source=str(path), allow_free=True)  # a rigid-ground case's surface
    assert not surf.bodies and len(surf.free) == 1 and surf.free_index == [0]
    f = surf.free[0]
    assert f.mass == pytest.approx(3000.0 * np.pi * 0.3**3 / 6.0) and f.radius == 0.15
    assert np.allclose(f.centre, [0.0, 0.0, 0.15])  # resting on the plane
    for call in (lambda: terrain_surface(t, source=str(path)), lambda: build_soil_block(t)):  # MPM soil
        with pytest.raises(ConfigError) as e:
            call()
        one_line(e.value, "free.toml: boulders[0].fixed: a free boulder moves on rigid ground only",
                 "allowed: fixed = true on MPM soil")
