from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh

from torchrl_uap.envs.fast_render import FastRenderXML, simplify_mesh_file


@pytest.fixture()
def dense_mesh(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=4)  # 5120 faces
    path = tmp_path / "sphere.stl"
    mesh.export(path)
    return path, len(mesh.faces)


def _xml(mesh_file: str) -> str:
    return f"""<mujoco>
  <compiler inertiagrouprange="0 0"/>
  <visual><quality shadowsize="2048"/></visual>
  <asset>
    <material name="shiny" reflectance="0.8"/>
    <mesh name="vis_only" file="{mesh_file}"/>
    <mesh name="shared" file="{mesh_file}"/>
    <mesh name="collision" file="{mesh_file}"/>
  </asset>
  <worldbody><body>
    <geom type="mesh" mesh="vis_only" contype="0" conaffinity="0" group="1" material="shiny"/>
    <geom type="mesh" mesh="shared" contype="0" conaffinity="0" group="1"/>
    <geom type="mesh" mesh="shared" group="0"/>
    <geom type="mesh" mesh="collision" group="0"/>
  </body></worldbody>
</mujoco>"""


def test_simplify_keeps_a_fraction_and_caches(dense_mesh, tmp_path):
    src, n_faces = dense_mesh
    cache = tmp_path / "cache"
    out = simplify_mesh_file(src, ratio=0.05, min_faces=100, cache_dir=cache)
    simplified = trimesh.load(out, force="mesh")
    assert 100 <= len(simplified.faces) <= 0.08 * n_faces
    # the decimated sphere is still a sphere (connectivity kept, no shredding)
    radii = np.linalg.norm(simplified.vertices, axis=1)
    assert np.abs(radii - 1.0).max() < 0.05
    mtime = os.path.getmtime(out)
    assert simplify_mesh_file(src, ratio=0.05, min_faces=100, cache_dir=cache) == out
    assert os.path.getmtime(out) == mtime  # second call reuses the cache
    assert [p.suffix for p in cache.iterdir()] == [".obj"]  # no temporary files left behind


def test_small_meshes_are_left_alone(dense_mesh, tmp_path):
    src, n_faces = dense_mesh
    assert simplify_mesh_file(src, ratio=0.05, min_faces=n_faces, cache_dir=tmp_path) == src


def test_processor_touches_only_what_is_drawn(dense_mesh, tmp_path):
    src, _ = dense_mesh
    out = ET.fromstring(FastRenderXML(cache_dir=tmp_path)(_xml(str(src))))
    assert out.find("asset/material").get("reflectance") == "0"
    quality = out.find("visual/quality")
    assert quality.get("offsamples") == "0" and quality.get("shadowsize") == "2048"
    meshes = {m.get("name"): m.get("file") for m in out.iter("mesh")}
    assert meshes["vis_only"] != str(src)
    assert meshes["collision"] == str(src)
    assert meshes["shared"] == str(src)  # the colliding geom keeps the original ...
    assert meshes["shared__fastvis"] == meshes["vis_only"]  # ... the visual one gets its own copy
    geoms = list(out.iter("geom"))
    assert [g.get("mesh") for g in geoms] == ["vis_only", "shared__fastvis", "shared", "collision"]


def test_processed_model_compiles_with_same_inertia(dense_mesh, tmp_path):
    import mujoco

    src, _ = dense_mesh
    xml = _xml(str(src))
    a = mujoco.MjModel.from_xml_string(xml)
    b = mujoco.MjModel.from_xml_string(FastRenderXML(cache_dir=tmp_path)(xml))
    np.testing.assert_array_equal(a.body_mass, b.body_mass)
    np.testing.assert_array_equal(a.body_inertia, b.body_inertia)
    assert b.vis.quality.offsamples == 0


def test_bad_ratio_is_rejected():
    with pytest.raises(ValueError, match="simplify_ratio"):
        FastRenderXML(simplify_ratio=0.0)
