"""Error of a receiver bake against a reference: rel-L1, RMSE and PSNR at two filter widths.

After Celarek et al. 2019, *Quantifying the Error of Light Transport Algorithms*: the same
error measured at the bake's texels and through a box filter ``WIDE`` texels wide (block
means over WIDE × WIDE texels), because an estimator's error depends on the scale it is looked
at — noise averages out under a wider filter, bias does not.

Images are flat (H·W,) irradiances in W/m² in the bake's texel layout, with the reference's
patch areas (H·W,) m² (the surface each texel covers). Every sum is weighted by that area, so
all receivers together (``compare``) count each square metre once: the total rel-L1 is the
fraction of the reference's flux that the estimate puts in the wrong place (flux-weighted),
and the RMSE is the root of the area-mean squared error, W/m². PSNR = 20·log₁₀(peak / RMSE) dB
with peak the reference's largest value at that filter width over the receivers compared.
A wide block's value is the flux-weighted mean Σ E·A / Σ A of its texels (the flux over the
block's area), so filtering conserves energy.
"""

import numpy as np

WIDE = 4  # texels a side of the wide box filter
METRICS = ("rel_l1", "rmse", "psnr")


def box_filter(image, area, width, height, factor=WIDE):
    """(image (h·w,), area (h·w,)) of WIDE-texel blocks: block means Σ E·A / Σ A, W/m², and block
    areas Σ A, m²; h = ⌈height/factor⌉, w = ⌈width/factor⌉ (edge blocks hold fewer texels)."""
    factor = max(1, int(factor))
    rows, cols = -(-height // factor), -(-width // factor)
    j, i = np.divmod(np.arange(width * height), width)
    block = (j // factor) * cols + i // factor
    area = np.asarray(area, dtype=np.float64)
    flux = np.bincount(block, weights=np.asarray(image, dtype=np.float64) * area, minlength=rows * cols)
    total = np.bincount(block, weights=area, minlength=rows * cols)
    return np.divide(flux, total, out=np.zeros_like(flux), where=total > 0), total


def errors(estimates, references, areas, masks=None):
    """rel-L1, RMSE (W/m²), PSNR (dB) and peak (W/m²) of flat images summed over receivers.

    estimates, references, areas: lists (one per receiver) of (n,) arrays; masks: optional
    lists of (n,) bool, the texels compared (default: every texel with area > 0).
    """
    abs_sum = ref_sum = sq_sum = area_sum = 0.0
    peak = 0.0
    for k, (estimate, reference, area) in enumerate(zip(estimates, references, areas)):
        keep = np.asarray(area) > 0.0
        if masks is not None:
            keep &= np.asarray(masks[k], dtype=bool)
        e, r, a = (np.asarray(x, dtype=np.float64)[keep] for x in (estimate, reference, area))
        e = np.where(np.isfinite(e), e, 0.0)
        abs_sum += float(np.sum(np.abs(e - r) * a))
        ref_sum += float(np.sum(np.abs(r) * a))
        sq_sum += float(np.sum((e - r) ** 2 * a))
        area_sum += float(a.sum())
        peak = max(peak, float(r.max(initial=0.0)))
    rel = abs_sum / ref_sum if ref_sum > 0.0 else (0.0 if abs_sum == 0.0 else float("inf"))
    rmse = float(np.sqrt(sq_sum / area_sum)) if area_sum > 0.0 else 0.0
    psnr = 20.0 * np.log10(peak / rmse) if rmse > 0.0 and peak > 0.0 else float("inf")
    return {"rel_l1": float(rel), "rmse": rmse, "psnr": float(psnr), "peak": peak}


def compare(estimates, references, areas, width, height, masks=None, names=None, factor=WIDE):
    """Errors at the texels (``texel``) and through the WIDE box filter (``wide``), for all
    receivers together (``all``) and for each (``receivers``: {name: {texel, wide}})."""
    names = list(names) if names is not None else [str(k) for k in range(len(references))]
    wide_e, wide_r, wide_a, wide_m = [], [], [], []
    for k, (estimate, reference, area) in enumerate(zip(estimates, references, areas)):
        keep = np.asarray(area) > 0.0
        if masks is not None:
            keep &= np.asarray(masks[k], dtype=bool)
        masked_area = np.where(keep, area, 0.0)
        e, a = box_filter(estimate, masked_area, width, height, factor)
        r, _ = box_filter(reference, masked_area, width, height, factor)
        wide_e.append(e)
        wide_r.append(r)
        wide_a.append(a)
        wide_m.append(a > 0.0)
    result = {"all": {"texel": errors(estimates, references, areas, masks),
                      "wide": errors(wide_e, wide_r, wide_a, wide_m)},
              "receivers": {}}
    for k, name in enumerate(names):
        mask = None if masks is None else [masks[k]]
        result["receivers"][name] = {"texel": errors([estimates[k]], [references[k]], [areas[k]], mask),
                                     "wide": errors([wide_e[k]], [wide_r[k]], [wide_a[k]], [wide_m[k]])}
    return result
