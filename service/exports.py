"""Model download formats: the stored mrcal .cameramodel text as is, or an
export through calib.io.exports (OpenCV FileStorage YAML, ROS camera_info,
Kalibr camchain) built from the result document's numbers, so an
OPENCV_FISHEYE camera exports its Kannala-Brandt intrinsics (its
.cameramodel holds an OPENCV8 approximation). Lens models a format cannot
hold are refitted by calib.io.exports, which says so in the file (and the
pipeline in the result's warnings)."""
from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any

from calib.io import exports as calib_exports
from service.api_error import ApiError

YAML = "application/x-yaml"
# format -> (media type, file extension)
EXPORTS = {"cameramodel": ("text/plain; charset=utf-8", "cameramodel"),
           "opencv-yaml": (YAML, "yml"),
           "ros": (YAML, "yaml"),
           "kalibr": (YAML, "yaml")}
STEREO_FORMATS = ("opencv-yaml", "ros", "kalibr")


@dataclass(frozen=True)
class Download:
    body: bytes
    media_type: str
    filename: str


def export_camera(model_text: str, cam_doc: dict[str, Any]) -> Any:
    """What calib.io.exports exports for one camera: the document's own
    numbers for an OPENCV_FISHEYE camera (with the model file's pose), else
    the stored mrcal.cameramodel."""
    import mrcal

    model = mrcal.cameramodel(io.StringIO(model_text))
    if cam_doc.get("lensmodel") == calib_exports.FISHEYE and cam_doc.get("intrinsics") and cam_doc.get("imagersize"):
        return {"lensmodel": calib_exports.FISHEYE, "intrinsics": cam_doc["intrinsics"],
                "imagersize": cam_doc["imagersize"], "rt_cam_ref": model.rt_cam_ref()}
    return model


def _unsupported(what: str, fmt: str, e: Exception) -> ApiError:
    return ApiError(422, "unsupported_format", f"cannot export {what} as {fmt}: {e}", {"format": fmt})


def export_model(fmt: str, model_text: str, cam_doc: dict[str, Any], *, job_id: str, camera: int,
                 serial: str | None = None, rostopic: str | None = None) -> Download:
    """One camera's model in format ``fmt``. Raises ApiError 422 when the
    model cannot be exported to ``fmt``."""
    media_type, ext = EXPORTS[fmt]
    filename = calib_exports.export_filename(fmt, camera, serial, job_id=job_id)
    if fmt == "cameramodel":
        return Download(model_text.encode(), media_type, filename)
    cam = export_camera(model_text, cam_doc)
    try:
        files = calib_exports.mono_exports(cam, [fmt], camera=camera, serial=serial, rms=cam_doc.get("rms_px"),
                                           rostopic=rostopic)
    except (ValueError, NotImplementedError) as e:
        raise _unsupported(str(cam_doc.get("lensmodel") or "this model"), fmt, e) from None
    (text,) = files.values()
    return Download(text.encode(), media_type, filename)


def export_stereo(fmt: str, model_texts: list[str], cam_docs: list[dict[str, Any]], *, job_id: str,
                  serials: list[str], rms: float | None, camera: int | None = None,
                  rostopics: list[str] | None = None) -> Download:
    """A rig in format ``fmt``: one OpenCV stereo file, one Kalibr camchain,
    and for ROS one camera_info file per camera (``camera`` 0 or 1 picks
    one; None gives both in a zip). Raises ApiError 422."""
    cams = [export_camera(t, d) for t, d in zip(model_texts, cam_docs, strict=True)]
    try:
        files = calib_exports.stereo_exports(cams[0], cams[1], [fmt], serials=serials, rms=rms, rostopics=rostopics)
    except (ValueError, NotImplementedError) as e:
        raise _unsupported("this rig", fmt, e) from None
    if fmt != "ros":
        (text,) = files.values()
        return Download(text.encode(), YAML, f"{calib_exports.safe_name_part(job_id)}-{next(iter(files))}")
    names = list(files)  # camera 0's file, then camera 1's
    if camera is not None:
        return Download(files[names[camera]].encode(), YAML,
                        f"{calib_exports.safe_name_part(job_id)}-{names[camera]}")
    body = calib_exports.zip_files({f"{calib_exports.safe_name_part(job_id)}-{n}": files[n] for n in names})
    return Download(body, "application/zip", f"{calib_exports.safe_name_part(job_id)}-stereo.ros.zip")
