"""``/v1/reconstructions``: submit a photo and/or detections, follow the job, fetch its files."""

from __future__ import annotations

import re
from typing import Annotated, Any

from fastapi import APIRouter, Depends, File, Form, Query, Request, UploadFile
from fastapi.responses import FileResponse, JSONResponse, Response
from starlette.concurrency import run_in_threadpool

from holoscene.errors import InputError
from service.errors import ApiError, ErrorBody
from service.jobs import JobService
from service.schemas import JobStatus, JobWithResult, job_status
from service.security import require_api_key
from service.tasks import ReconstructionInputs, write_reconstruction_inputs
from service.uploads import parse_json_object, read_upload, sniff_image

PREFIX = "/v1/reconstructions"
router = APIRouter(prefix=PREFIX, tags=["reconstructions"],
                   dependencies=[Depends(require_api_key)])

_ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorBody, "description": "missing or wrong X-API-Key"},
    404: {"model": ErrorBody, "description": "no such job"},
}
#: OpenAPI links from a submission to the operations on its job (clients and fuzzers follow them).
_LINKS = {
    name: {"operationId": op, "parameters": {"job_id": "$response.body#/id"}}
    for name, op in [("status", "getReconstruction"), ("result", "getResult"),
                     ("scene", "getScene"), ("report", "getReport"), ("overlay", "getOverlay"),
                     ("viewer", "getViewer"), ("check_picture", "getCheckPicture"),
                     ("delete", "deleteReconstruction")]
}
_FILE_ERRORS = {**_ERRORS, 409: {"model": ErrorBody, "description": "job not done (or failed)"}}


def jobs(request: Request) -> JobService:
    return request.app.state.jobs


def _status_response(job, status_code: int, finished: bool = False,
                     result: dict | None = None) -> JSONResponse:
    """The status body; ``finished`` answers ``?wait=`` (the body then has ``result``)."""
    base = f"{PREFIX}/{job.id}"
    body = job_status(job, base)
    if finished:
        body = JobWithResult(**body.model_dump(), result=result)
    return JSONResponse(body.model_dump(mode="json"), status_code=status_code,
                        headers={"Location": base})


#: The multipart fields; a library error's JSON path that starts elsewhere lies in detections.
_FIELDS = ("image", "detections", "options")


def _check(service: JobService, inputs: ReconstructionInputs, camera_field: bool) -> None:
    """Sniff the image, then the pipeline's checks; library JSON paths get their field's name."""
    if inputs.image is not None:
        sniff_image(inputs.image, service.settings.max_pixels, "image")
    try:
        service.validate(inputs)
    except InputError as exc:
        roots = (*_FIELDS, "camera") if camera_field else _FIELDS
        if re.split(r"[.\[]", exc.field, maxsplit=1)[0] in roots:
            raise
        raise InputError(f"detections.{exc.field}", exc.message) from None


def _with_camera(inputs: ReconstructionInputs, camera: str) -> ReconstructionInputs:
    """Put the ``camera`` field's intrinsics into the detections document."""
    if inputs.detections is None:
        raise ApiError(422, "invalid_request", "camera intrinsics go with a detections file (with "
                       "a photo alone its EXIF focal length or the default f = 0.6 x the image diagonal is used)", "camera")
    if "camera" in inputs.detections:
        raise ApiError(422, "invalid_request", "the detections file has a camera already",
                       "camera")
    detections = {**inputs.detections, "camera": parse_json_object(camera, "camera")}
    return ReconstructionInputs(detections=detections, image=inputs.image, options=inputs.options)


async def _read_inputs(service: JobService, image: UploadFile | None,
                       detections: UploadFile | None, options: str | None) -> ReconstructionInputs:
    limit = service.settings.max_json_bytes
    image_bytes = None
    if image is not None:
        image_bytes = await read_upload(image, "image", service.settings.max_upload_bytes)
    detections_obj = None
    if detections is not None:
        detections_obj = parse_json_object(await read_upload(detections, "detections", limit),
                                           "detections")
    if image_bytes is None and detections_obj is None:
        raise ApiError(422, "missing_input", "send an image, a detections file, or both",
                       "detections")
    if options is not None and len(options.encode()) > limit:
        raise ApiError(413, "too_large", f"larger than the limit of {limit} bytes", "options")
    options_obj = parse_json_object(options, "options") if options else {}
    return ReconstructionInputs(detections=detections_obj, image=image_bytes, options=options_obj)


@router.post(
    "",
    operation_id="submitReconstruction",
    status_code=202,
    response_model=JobStatus,
    summary="Submit a reconstruction job",
    responses={
        **_ERRORS,
        200: {"model": JobWithResult, "description": "finished within ?wait= seconds"},
        202: {"description": "queued; follow the Location header", "links": _LINKS},
        413: {"model": ErrorBody, "description": "upload too large"},
        422: {"model": ErrorBody, "description": "invalid input; `field` names it"},
        503: {"model": ErrorBody, "description": "queue full; see Retry-After"},
    },
)
async def submit(
    request: Request,
    image: Annotated[UploadFile | None, File(description="a photo: JPEG, PNG, WebP, BMP, TIFF or GIF (what the CLI reads)")] = None,
    detections: Annotated[UploadFile | None, File(
        description="detections JSON (the project's format or OpenPose JSON)")] = None,
    camera: Annotated[str | None, Form(
        description='intrinsics as JSON text {"fx", "fy", "cx", "cy"} (pixels), e.g. for '
                    "OpenPose JSON; default f = 0.6 x the image diagonal")] = None,
    options: Annotated[str | None, Form(
        description='options as JSON text, e.g. {"stage2": true} or {"camera_tilt": {"pitch": 0.26, '
                    '"roll": 0.0}} (a measured camera tilt, radians)')] = None,
    wait: Annotated[float, Query(
        ge=0, description="seconds to wait for the result before answering 202")] = 0,
) -> JSONResponse:
    """Queue a job: an image and/or detections in; 202 with the job id and a Location header.

    Without detections the built-in detectors run (422 with install instructions if they are
    not installed). With ``?wait=SECONDS`` the answer is 200 with the result if the job
    finishes within that time.
    """
    service = jobs(request)
    if wait > service.settings.max_wait_s:
        raise ApiError(422, "invalid_request",
                       f"wait may be at most {service.settings.max_wait_s:g} seconds", "wait")
    inputs = await _read_inputs(service, image, detections, options)
    if camera:
        inputs = _with_camera(inputs, camera)
    await run_in_threadpool(_check, service, inputs, bool(camera))
    job = await run_in_threadpool(
        service.enqueue, "reconstruction", lambda d: write_reconstruction_inputs(d, inputs))
    if wait > 0:
        job = await service.wait(job.id, wait) or job
    if job.status == "done":
        result_path = service.output_file(job, "result.json")
        result = parse_json_object(await run_in_threadpool(result_path.read_bytes), "result")
        return _status_response(job, 200, finished=True, result=result)
    if job.status == "failed":
        return _status_response(job, 200, finished=True)
    return _status_response(job, 202)


@router.get("/{job_id}", operation_id="getReconstruction", response_model=JobStatus, responses=_ERRORS, summary="Job status")
async def status(request: Request, job_id: str) -> JSONResponse:
    """Status (``queued``, ``running`` with stage and progress, ``done``, ``failed`` with the
    reason) and timings."""
    job = await run_in_threadpool(jobs(request).lookup, job_id)
    return _status_response(job, 200)


def _file(request: Request, job_id: str, name: str, media_type: str) -> FileResponse:
    service = jobs(request)
    job = service.lookup(job_id)
    return FileResponse(service.output_file(job, name), media_type=media_type)


def _content(media_type: str, description: str) -> dict[int | str, dict[str, Any]]:
    return {**_FILE_ERRORS, 200: {"content": {media_type: {}}, "description": description}}


@router.get("/{job_id}/result", operation_id="getResult", responses=_content("application/json", "the result JSON"),
            response_class=FileResponse, summary="Result JSON")
def result(request: Request, job_id: str) -> FileResponse:
    """The result: body, objects, floor, layout, camera, in one metric frame."""
    return _file(request, job_id, "result.json", "application/json")


@router.get("/{job_id}/scene.glb", operation_id="getScene", responses=_content("model/gltf-binary", "the GLB scene"),
            response_class=FileResponse, summary="Scene as GLB")
def scene(request: Request, job_id: str) -> FileResponse:
    """The reconstructed scene as binary glTF (+y up, metres)."""
    return _file(request, job_id, "scene.glb", "model/gltf-binary")


@router.get("/{job_id}/report", operation_id="getReport", responses=_content("application/json", "the physics report"),
            response_class=FileResponse, summary="Physics report")
def report(request: Request, job_id: str) -> FileResponse:
    """The physics check of the result (404 when the check was skipped)."""
    return _file(request, job_id, "report.json", "application/json")


@router.get("/{job_id}/overlay.png", operation_id="getOverlay", responses=_content("image/png", "the overlay image"),
            response_class=FileResponse, summary="Meshes drawn over the image")
def overlay(request: Request, job_id: str) -> FileResponse:
    """The meshes drawn over the input image."""
    return _file(request, job_id, "overlay.png", "image/png")


@router.get("/{job_id}/check.png", operation_id="getCheckPicture",
            responses=_content("image/png", "the physics check's picture"),
            response_class=FileResponse, summary="Physics check picture")
def check_picture(request: Request, job_id: str) -> FileResponse:
    """The physics check's own rendering of the scene, penetrating regions marked (404 when
    the check was skipped)."""
    return _file(request, job_id, "check.png", "image/png")


@router.delete("/{job_id}", operation_id="deleteReconstruction", status_code=204, responses=_ERRORS, response_class=Response,
               summary="Delete a job")
async def delete(request: Request, job_id: str) -> Response:
    """Remove the job and its files (a running job is cancelled)."""
    service = jobs(request)
    await run_in_threadpool(service.lookup, job_id)
    await run_in_threadpool(service.store.delete, job_id)
    return Response(status_code=204)
