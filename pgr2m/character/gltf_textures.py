"""A glTF character's files and textures: what lies beside it, what its materials point at, what travels out.

A ``.gltf`` names its buffer and its images by ``uri``: a file beside it (:func:`file_beside`, never outside its
folder), or ``data:`` with the bytes inline. Its textures reach the output one way: :func:`embed_images` puts
every image kept in a file into the document's binary data, so an output written anywhere carries them.
:func:`check_textures` refuses, before anything is written, a document whose materials, textures or images the
output would carry on broken (an index past its list, inline data that is not base64 or not an image): the
written file was invalid glTF (an audit). A texture file that is merely missing is said and its reference kept.
"""

from __future__ import annotations

import base64
import binascii
import logging
from pathlib import Path
from typing import Any

from pgr2m.errors import InputError

log = logging.getLogger(__name__)

__all__ = ["MAX_GLTF_BYTES", "file_beside", "embed_images", "check_textures"]

MAX_GLTF_BYTES = 256 * 2**20  # the largest glTF/GLB character (and external buffer) read

#: the image formats a glTF's textures are (PNG and JPEG in the core; WebP and KTX2 by extensions), by magic bytes
IMAGE_TYPES = {b"\x89PNG\r\n\x1a\n": "image/png", b"\xff\xd8\xff": "image/jpeg", b"RIFF": "image/webp",
               b"\xabKTX 20\xbb\r\n\x1a\n": "image/ktx2"}
_EMBEDDED = ("image/png", "image/jpeg")        # what a texture file beside the glTF may be to travel in the output


def _image_type(data: bytes) -> str | None:
    mime = next((m for magic, m in IMAGE_TYPES.items() if data.startswith(magic)), None)
    return None if mime == "image/webp" and data[8:12] != b"WEBP" else mime


def file_beside(path: Path, uri: str, what: str) -> Path:
    """Return the file a glTF's ``uri`` names beside it (or below), never elsewhere, at most MAX_GLTF_BYTES."""
    from urllib.parse import unquote

    rel = Path(unquote(uri))
    if not rel.parts or rel.is_absolute() or ".." in rel.parts or ":" in rel.parts[0]:
        raise InputError(f"{path}: {what} uri {uri!r} points outside the glTF's folder; expected a file beside it "
                         "(or a data: uri)")
    file = path.parent / rel
    if not file.is_file():
        raise InputError(f"{path}: {what} file {uri!r} is not a file beside it")
    if not file.resolve().is_relative_to(path.parent.resolve()):      # a link beside it to a file elsewhere
        raise InputError(f"{path}: {what} file {uri!r} is a link to a file outside the glTF's folder; expected a "
                         "file beside it")
    if file.stat().st_size > MAX_GLTF_BYTES:
        raise InputError(f"{path}: {what} file {uri!r} is over {MAX_GLTF_BYTES // 2**20} MB")
    return file


def _index(value: Any, n: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value < n


def _texture_refs(node: Any, where: str):
    """Yield (pointer, index) for every texture reference ``{"index": i}`` under a material (its *Texture keys)."""
    if isinstance(node, dict):
        for key, value in node.items():
            if key.endswith("Texture") and isinstance(value, dict):
                yield f"{where}/{key}/index", value.get("index")
            yield from _texture_refs(value, f"{where}/{key}")
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _texture_refs(value, f"{where}/{i}")


def check_textures(doc: dict[str, Any], path: Path) -> None:
    """Refuse (InputError) materials, textures and images that the output would carry on broken.

    Every primitive's material, every material's texture, every texture's image and sampler must be an index of
    its list; an image with inline data (a ``data:`` uri) must hold base64 of an image; one in a buffer view must
    name its view and its mimeType (the view's range is :func:`pgr2m.character.skeleton._check_gltf`'s)."""
    lists = {}
    for key in ("images", "textures", "samplers", "materials", "meshes", "bufferViews"):
        value = doc.get(key) or []
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise InputError(f"{path}: glTF {key!r} must be a list of objects")
        lists[key] = value
    n = {k: len(v) for k, v in lists.items()}

    def bad(pointer: str, what: str) -> InputError:
        return InputError(f"{path}: {pointer} {what} (a damaged glTF: its output would not be valid glTF either)")

    for m, mesh in enumerate(lists["meshes"]):
        for p, prim in enumerate(mesh.get("primitives") or []):
            if isinstance(prim, dict) and "material" in prim and not _index(prim["material"], n["materials"]):
                raise bad(f"/meshes/{m}/primitives/{p}/material", f"is {prim['material']!r}; expected a material "
                          f"index 0 … {n['materials'] - 1}" if n["materials"] else "names a material; it has none")
    for m, material in enumerate(lists["materials"]):
        for pointer, i in _texture_refs(material, f"/materials/{m}"):
            if not _index(i, n["textures"]):
                raise bad(pointer, f"is {i!r}; expected a texture index 0 … {n['textures'] - 1}"
                          if n["textures"] else "names a texture; it has none")
    for t, texture in enumerate(lists["textures"]):
        sources = [("source", texture.get("source"))] if "source" in texture else []
        for ext, body in (texture.get("extensions") or {}).items():
            if isinstance(body, dict) and "source" in body:
                sources.append((f"extensions/{ext}/source", body["source"]))
        for key, i in sources:
            if not _index(i, n["images"]):
                raise bad(f"/textures/{t}/{key}", f"is {i!r}; expected an image index 0 … {n['images'] - 1}"
                          if n["images"] else "names an image; it has none")
        if "sampler" in texture and not _index(texture["sampler"], n["samplers"]):
            raise bad(f"/textures/{t}/sampler", f"is {texture['sampler']!r}; expected a sampler index")
    for i, image in enumerate(lists["images"]):
        uri = image.get("uri")
        if "bufferView" in image:
            if not _index(image["bufferView"], n["bufferViews"]) or not isinstance(image.get("mimeType"), str):
                raise bad(f"/images/{i}", "needs a bufferView index of the file and a mimeType with it")
        elif isinstance(uri, str) and uri.startswith("data:"):
            try:
                data = base64.b64decode(uri.split(",", 1)[1], validate=True)
            except (IndexError, binascii.Error, ValueError):
                raise bad(f"/images/{i}/uri", "is a data: uri that is not base64 data") from None
            if _image_type(data) is None:
                raise bad(f"/images/{i}/uri", "holds data that is not an image (expected PNG or JPEG)")
        elif not (isinstance(uri, str) and uri):
            raise bad(f"/images/{i}", "has neither a uri nor a bufferView")


def embed_images(doc: dict[str, Any], binary: bytes, path: Path) -> bytes:
    """Put the textures a glTF keeps in files beside it into its binary data; return the data.

    Each image with a file ``uri`` (PNG or JPEG, beside the glTF or below it) becomes a buffer view of buffer 0,
    so an output written anywhere carries its textures (before, a GLB written elsewhere pointed at files that
    were not beside it). One that cannot be taken (missing, outside the folder, not PNG/JPEG, too large) is said
    and keeps its reference."""
    images = doc.get("images") or []
    if not isinstance(images, list):
        return binary
    out = bytearray(binary)
    views = doc.setdefault("bufferViews", [])
    for i, img in enumerate(images):
        uri = img.get("uri") if isinstance(img, dict) else None
        if not (isinstance(uri, str) and uri) or uri.startswith("data:"):
            continue
        try:
            data = file_beside(path, uri, "texture").read_bytes()
        except (InputError, OSError) as exc:
            log.warning("%s: texture %d (%r) is not carried into the output: %s", path, i, uri, exc)
            continue
        mime = _image_type(data)
        if mime not in _EMBEDDED or len(out) + len(data) > MAX_GLTF_BYTES:
            log.warning("%s: texture %d (%r) is not carried into the output: %s", path, i, uri,
                        "not a PNG or JPEG file" if mime not in _EMBEDDED else
                        f"over {MAX_GLTF_BYTES // 2**20} MB in all")
            continue
        out.extend(b"\x00" * (-len(out) % 4))
        views.append({"buffer": 0, "byteOffset": len(out), "byteLength": len(data)})
        out.extend(data)
        del img["uri"]
        img["bufferView"], img["mimeType"] = len(views) - 1, mime
    if len(out) != len(binary):
        buffers = doc.setdefault("buffers", [{}])
        buffers[0] = {k: v for k, v in buffers[0].items() if k != "uri"} | {"byteLength": len(out)}
    return bytes(out)
