"""GeoTIFF height maps (optional extra: rasterio): the same ground as the .npy map of the
same heights, their spacing from the file's transform, and bad GeoTIFFs as one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from regolith_sim.config.errors import ConfigError
from regolith_sim.config.terrain import load_terrain
from regolith_sim.touchdown.surface import terrain_surface

rasterio = pytest.importorskip("rasterio")
from rasterio.transform import from_origin  # noqa: E402


def write_tif(path: Path, rows_north_first: np.ndarray, dx: float, dy: float, crs: str = "EPSG:32633",
              shear: float = 0.0, nodata: float | None = None) -> None:
    t = from_origin(500000.0, 4100000.0, dx, dy)
    if shear:
        t = t @ rasterio.Affine.shear(shear, 0.0)
    with rasterio.open(path, "w", driver="GTiff", height=rows_north_first.shape[0],
                       width=rows_north_first.shape[1], count=1, dtype="float32", crs=crs, transform=t,
                       nodata=nodata) as ds:
        ds.write(rows_north_first.astype(np.float32), 1)


def terrain(d: Path, name: str, file: str, extra: str = "") -> Path:
    p = d / name
    p.write_text(f'kind = "terrain"\n[topography]\nkind = "height_map"\nfile = "{file}"\n{extra}')
    return p


def test_geotiff_equals_the_npy_map_of_its_heights(tmp_path):
    # a tilted plane with a bump, 31 x 41 nodes at 0.1 m x 0.05 m; the rows of a GeoTIFF run north to south
    x = np.arange(41) * 0.1
    y = np.arange(31) * 0.05
    h = 0.02 * x[None, :] - 0.03 * y[:, None] + 0.1 * np.exp(-((x[None, :] - 2) ** 2 + (y[:, None] - 0.8) ** 2))
    h = h.astype(np.float32)  # rows along +y as the .npy convention
    np.save(tmp_path / "h.npy", h)
    write_tif(tmp_path / "h.tif", h[::-1, :], 0.1, 0.05)
    a = terrain_surface(load_terrain(terrain(tmp_path, "a.toml", "h.npy", "spacing = [0.1, 0.05]\n")))
    b = terrain_surface(load_terrain(terrain(tmp_path, "b.toml", "h.tif")))  # the spacing from the transform
    assert np.array_equal(a.heights, b.heights)
    assert np.allclose(a.spacing, b.spacing) and np.allclose(a.origin, b.origin)
    assert b.bounds() == pytest.approx((-2.0, 2.0, -0.75, 0.75))  # centred on x = y = 0 by default


def test_geotiff_in_feet_and_in_degrees(tmp_path):
    h = np.zeros((11, 11), np.float32)
    # NAD83 / Texas Central (US survey feet): 1 ft spacing is 0.3048006 m
    write_tif(tmp_path / "ft.tif", h, 1.0, 1.0, crs="EPSG:2277")
    s = terrain_surface(load_terrain(terrain(tmp_path, "ft.toml", "ft.tif")))
    assert s.spacing == pytest.approx([0.3048006, 0.3048006], rel=1e-6)
    write_tif(tmp_path / "deg.tif", h, 1e-5, 1e-5, crs="EPSG:4326")
    with pytest.raises(ConfigError) as e:
        terrain_surface(load_terrain(terrain(tmp_path, "deg.toml", "deg.tif")), source=str(tmp_path / "deg.toml"))
    msg = str(e.value)
    assert "\n" not in msg and "deg.toml: topography.spacing: deg.tif: a GeoTIFF in geographic coordinates" in msg
    s = terrain_surface(load_terrain(terrain(tmp_path, "deg2.toml", "deg.tif", "spacing = 1.0\n")))
    assert s.spacing == pytest.approx([1.0, 1.0])


def test_bad_geotiffs_give_one_line(tmp_path):
    h = np.zeros((11, 11), np.float32)
    h[2, 3] = -9999.0  # row 2 of the file (north first)
    write_tif(tmp_path / "hole.tif", h, 1.0, 1.0, nodata=-9999.0)  # a hole: nodata -> NaN
    write_tif(tmp_path / "shear.tif", np.zeros((11, 11)), 1.0, 1.0, shear=5.0)
    (tmp_path / "junk.tif").write_bytes(b"not a tiff")
    for name, words in (("hole", "1 NaN or infinite heights, the first at row 2, column 3"),
                        ("shear", "a rotated or sheared grid"), ("junk", "cannot read junk.tif")):
        with pytest.raises(ConfigError) as e:
            terrain_surface(load_terrain(terrain(tmp_path, f"{name}.toml", f"{name}.tif")),
                            source=str(tmp_path / f"{name}.toml"))
        msg = str(e.value)
        assert "\n" not in msg and "Traceback" not in msg and words in msg, msg
