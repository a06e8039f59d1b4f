"""The Trust block and the flagged-view warning card in the
report, from real pipeline runs (opencv_samples_stereo_9x6 left views;
mrcal backend for the trust figures, OpenCV backend with two views zoomed
1.3x as 'another camera' for the warning card and the explained absence of
the covariance-based figures)."""
from __future__ import annotations

import base64
import copy
import html
import io
import re

import numpy as np
import pytest
from PIL import Image

from calib.subset.diagnosis import REASON

TRUST_ALTS = ("prediction surface", "projection uncertainty working distance",
              "projection uncertainty infinity", "coverage map", "next view guidance")


def _imgs(html: str) -> dict[str, str]:
    """alt -> src of every <img> in html."""
    return {m[2]: m[1] for m in re.finditer(r'<img[^>]*src="([^"]+)"[^>]*alt="([^"]*)"', html)}


def _png(uri: str) -> Image.Image:
    m = re.fullmatch(r"data:image/(png|jpeg);base64,([A-Za-z0-9+/=]+)", uri)
    assert m, uri[:60]
    im = Image.open(io.BytesIO(base64.b64decode(m[2])))
    im.load()
    return im


def _summary(html: str) -> str:
    return html[html.index('id="summary"'):html.index("</section>", html.index('id="summary"'))]


def _trust(html: str, icam: int = 0) -> str:
    """Camera icam's Trust block (it is followed by the next <h3> heading)."""
    start = html.index(f'id="trust-{icam}"')
    return html[start:html.index("<h3>", start)]


def test_trust_block_follows_the_gates_with_every_figure(mono_result, mono_report_html):
    result, _ = mono_result
    q = result.document["cameras"][0]["quality"]
    summary = _summary(mono_report_html)
    assert summary.index("<th>gate</th>") < summary.index('id="trust-0"')  # right after the gates
    trust = _trust(summary)
    imgs = _imgs(trust)
    for alt in TRUST_ALTS:
        im = _png(imgs[alt])
        assert im.format == "PNG" and 300 <= im.size[0] <= 420, (alt, im.size)  # small figures
    assert f"MPE = {q['mpe_px']:.3g} px" in trust
    where = "" if q["roi"]["kind"] == "full" else " in the region of interest"  # default: the central disc
    assert f"{100 * q['coverage']:.0f} % of the cells{where} are covered" in trust
    nv = q["next_view"]
    assert nv["available"]
    guidance = html.unescape(re.search(r"<div class=\"guidance\"><b>Next view:</b> (.*?)\.</div>", trust, re.S)[1])
    assert guidance.startswith(f"capture the next view with the board in the {nv['region']} region, ")
    assert guidance.endswith(f"predicted MPE {nv['current_mpe_px']:.3g} -> {nv['predicted_mpe_px']:.3g} px")
    for axis in ("about_x", "about_y"):
        if nv["tilt_deg"][axis]:
            assert f"tilted {abs(nv['tilt_deg'][axis]):g} deg about {axis[-1]}" in guidance
    # each figure has a one-sentence operator explanation
    assert trust.count("<figcaption>") == len(TRUST_ALTS)
    # the camera section no longer draws the working-distance map a second time
    cam = mono_report_html[mono_report_html.index('id="camera-0"'):mono_report_html.index('id="images-0"')]
    assert "projection uncertainty" not in " ".join(_imgs(cam)) and 'href="#trust-0"' in cam


def test_prediction_surface_marks_the_mpe_at_its_maximum(mono_result):
    """The star drawn by heat_map(mark=) sits at the given pixel: rendered
    with the mark at the surface's argmax (an image corner here), the red
    star's pixels appear in that corner of the plot only."""
    from report import plots
    from report.render import grid_map

    result, _ = mono_result
    surf = grid_map(result.extras["prediction_surface"], result.extras["prediction_grid_px"])
    iy, ix = np.unravel_index(np.argmax(surf.values), surf.values.shape)
    x, y = float(surf.grid_x[ix]), float(surf.grid_y[iy])
    args = (surf.grid_x, surf.grid_y, surf.values, (640, 480), "t", "px")
    plain = np.asarray(_png(plots.heat_map(*args, log=True, width_in=4.2, dpi=90)).convert("RGB"), float)
    marked = np.asarray(_png(plots.heat_map(*args, log=True, mark=(x, y, ""), width_in=4.2, dpi=90))
                        .convert("RGB"), float)
    red = (np.abs(marked - [198, 40, 40]).sum(axis=2) < 60) & (np.abs(plain - marked).sum(axis=2) > 60)
    ys, xs = np.nonzero(red)
    assert len(xs) > 20
    # the imager area = the first run of columns / rows full of colour (the colour bar is the second)
    rgb = plain
    colour = (rgb.max(axis=2) - rgb.min(axis=2)) > 40

    def first_run(profile):
        on = np.flatnonzero(profile > 0.5 * profile.max())
        end = on[0] + np.argmax(np.diff(np.r_[on, on[-1] + 2]) > 1)
        return on[0], on[end - on[0]] if end - on[0] < len(on) else on[-1]

    x0, x1 = first_run(colour.sum(axis=0))
    y0, y1 = first_run(colour[:, x0:x1 + 1].sum(axis=1))
    assert (np.median(xs) - x0) / (x1 - x0) == pytest.approx(x / 640, abs=0.06)
    assert (np.median(ys) - y0) / (y1 - y0) == pytest.approx(y / 480, abs=0.06)


def test_next_view_text_says_which_edge_is_nearer(mono_result):
    """The sentence's 'top/bottom edge nearer the camera' (from the projected
    board outline: the longer edge) agrees with the pose's real depths."""
    import mrcal

    from calib.boards import parse_board
    from calib.quality.guidance import candidate_pose
    from calib.quality.uncertainty import build_context
    from report.render import board_quad, next_view_text

    result, _ = mono_result
    sol = result.cameras[0]
    board = result.document["config"]["board"]
    nv = dict(result.document["cameras"][0]["quality"]["next_view"])
    ctx = build_context(sol.model, sol.model.optimization_inputs())
    b = parse_board(board)
    for tilt in ({"about_x": 35.0, "about_y": 0.0}, {"about_x": -35.0, "about_y": 0.0},
                 {"about_x": 0.0, "about_y": 35.0}, {"about_x": 0.0, "about_y": -35.0}):
        rt = candidate_pose(ctx, b, np.array(nv["center_px"]), nv["distance_m"], tilt["about_x"], tilt["about_y"])
        quad = board_quad(list(rt), board, sol.lensmodel, np.asarray(sol.intrinsics))
        text = next_view_text({**nv, "tilt_deg": tilt}, None, quad)
        obj = b.object_points().reshape(b.rows, b.cols, 3)
        z = mrcal.transform_point_rt(rt, obj)[..., 2]
        if tilt["about_x"]:
            want = "top" if z[0].mean() < z[-1].mean() else "bottom"
            assert f"tilted 35 deg about x ({want} edge nearer the camera)" in text
        else:
            want = "left" if z[:, 0].mean() < z[:, -1].mean() else "right"
            assert f"tilted 35 deg about y ({want} edge nearer the camera)" in text
    plain = next_view_text({**nv, "tilt_deg": {"about_x": 0.0, "about_y": 0.0}, "current_mpe_px": 22.74,
                             "predicted_mpe_px": 1.0308, "region": "top-left", "distance_m": 0.31}, None)
    assert plain == ("capture the next view with the board in the top-left region, facing the camera "
                     "(not tilted), about 0.31 m from the camera; predicted MPE 22.7 -> 1.03 px")


def test_flagged_views_first_in_the_summary(foreign_result):
    from report.render import render_report

    result, images, foreign = foreign_result
    sub = result.document["subset"]
    dropped = {d["image"]: d for d in sub["dropped"]}
    assert set(foreign) <= {n for n, d in dropped.items() if d["flagged"]}
    html = render_report(result, images)
    summary = _summary(html)
    card = summary[summary.index('id="flagged-views"'):summary.index("<h3>Camera 0")]
    # the card comes before every camera block and lists each foreign view with reason, errors, thumbnail
    assert summary.index('id="flagged-views"') < summary.index("<h3>Camera 0") < summary.index('id="trust-0"')
    assert f"{len(foreign)} views inconsistent with the others" in card
    imgs = _imgs(card)
    for name in foreign:
        assert f"<b>{name}</b>" in card
        thumb = _png(imgs[f"flagged {name}"])
        assert thumb.format == "JPEG" and thumb.size[0] == 320
        assert f"{dropped[name]['own_error_px']:.3g} px" in card
    assert card.count(REASON) == len(foreign)
    # flagged views first: the worst listed before any view the search merely left out
    order = [m[1] for m in re.finditer(r"<code><b>([^<]+)</b></code>", card)]
    assert set(order[:len(foreign)]) == set(foreign)
    # the per-image table marks them as dropped, with the diagnosis' reason
    table = html[html.index('<table class="images">'):]
    table = table[:table.index("</table>")]
    rows = {name: cls for cls, name in re.findall(
        r'<tr class="([^"]*)">\s*<td class="num">\d+</td>\s*<td><a[^>]*><code>([^<]+)</code>', table)}
    assert len(rows) == 13
    for name, cls in rows.items():
        assert ("dropped" in cls) == (name in dropped), name
    for name in foreign:
        row = re.search(rf"<code>{re.escape(name)}</code>.*?</tr>", table, re.S)[0]
        assert '<span class="tag drop">flagged</span>' in row and REASON in row


def test_opencv_backend_explains_the_missing_trust_figures(foreign_result):
    from report.render import render_report

    result, images, _ = foreign_result
    q = result.document["cameras"][0]["quality"]
    assert q["mpe_px"] is None and q["uncertainty_px"] is None
    trust = _trust(_summary(render_report(result, images)))
    imgs = _imgs(trust)
    assert set(imgs) == {"coverage map"}  # the only figure that needs no covariance
    _png(imgs["coverage map"])
    assert ("No prediction surface and MPE, projection-uncertainty maps or next-view guidance: "
            "the opencv solve keeps no optimization inputs. Calibrate with the mrcal backend") in trust
    assert 'class="guidance"' not in trust


def test_documents_without_quality_or_subset_render_as_before(mono_result):
    """An older document (no quality, no subset) has no Trust block and no
    warning card; the camera section then draws mrcal's own uncertainty map."""
    from calib.pipeline import PipelineResult
    from report.render import render_report

    result, images = mono_result
    doc = copy.deepcopy(result.document)
    del doc["cameras"][0]["quality"]
    doc.pop("subset", None)
    html = render_report(PipelineResult(doc, result.cameras, result.observations, {}), images)
    assert 'id="trust-' not in html and 'id="flagged-views"' not in html
    assert 'alt="projection uncertainty map"' in html and "Projection uncertainty at infinity" in html
    # quality present but the grids missing from extras: every trust figure but none drawn, each explained
    doc = copy.deepcopy(result.document)
    html = render_report(PipelineResult(doc, result.cameras, result.observations, {}), images)
    trust = _trust(_summary(html))
    assert _imgs(trust).keys() == {"next view guidance"}  # drawn from the document's next_view alone
    assert "No prediction surface and MPE or projection-uncertainty maps: the job kept no grids" in trust
    assert "No coverage map" in trust


def test_stereo_dropped_pair_shows_both_thumbnails():
    """A dropped stereo pair (subset.dropped[i]["images"] = both names) puts
    both cameras' thumbnails in the card and marks both per-image rows."""
    from report.render import flagged_views

    cams = [{"rows": [{"name": n, "thumb": f"data:image/jpeg;base64,{i}{n}"} for n in ("a.png", "b.png")]}
            for i in range(2)]
    cams[1]["rows"][0]["name"] = "a_right.png"
    sub = {"dropped": [{"image": "b.png", "reason": "excluded by the subset search", "own_error_px": 0.3,
                        "effect_on_e_px": 0.01, "flagged": False},
                       ],
           "diagnosis": [{"image": "a.png", "flagged": True, "reason": REASON, "error_px": 2.0,
                          "loo_error_px": 2.5, "z": 9.0, "in_subset": True},
                         {"image": "b.png", "flagged": False, "error_px": 0.3, "loo_error_px": 0.3, "z": 0.1,
                          "in_subset": False}]}
    sub["dropped"].append({"image": "a.png", "images": ["a.png", "a_right.png"], "reason": REASON,
                           "own_error_px": 2.0, "effect_on_e_px": 0.4, "flagged": True})
    card = flagged_views(sub, cams)
    assert [v["image"] for v in card["views"]] == ["a.png", "b.png"]  # flagged first
    assert card["n_flagged"] == 1
    pair = card["views"][0]
    assert [(t["camera"], t["name"]) for t in pair["thumbs"]] == [(0, "a.png"), (1, "a_right.png")]
    assert cams[0]["rows"][0]["flagged"] and cams[1]["rows"][0]["flagged"]
    assert cams[0]["rows"][1]["dropped"] == "excluded by the subset search" and not cams[0]["rows"][1]["flagged"]
    assert flagged_views({"dropped": [], "diagnosis": []}, cams) is None
