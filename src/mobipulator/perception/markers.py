"""True-size printouts of a layout's tags (PDF pages or one PNG), each with its id and a scale bar.

Every tag is drawn with its one-cell white quiet zone and a thin grey cut line around it; its
outer black square measures exactly the layout's ``size``. A PDF is A4 pages (the images are
embedded unresampled, so a printer at 100 % gives true size); a PNG is one A4-wide image at
``dpi`` whose physical resolution is written into the file. A 100 mm scale bar on every page lets
one check the printer's scaling with a ruler.
"""

from __future__ import annotations

from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator.atomic import atomic_path, check_output_file
from mobipulator.errors import InvalidValueError
from mobipulator.perception import _cv
from mobipulator.perception.layout import Layout, TagSpec

A4_MM = (210.0, 297.0)
MARGIN_MM = 12.0
GAP_MM = 8.0
LABEL_MM = 6.0
BAR_MM = 100.0
BAR_SPACE_MM = 16.0  # page bottom kept for the scale bar
SUFFIXES = (".pdf", ".png")
#: Most pixels of a PNG printout, all pages together (1.5 billion: 42 A4 pages at 600 dpi).
MAX_PNG_PIXELS = 1_500_000_000


@dataclass(frozen=True)
class Placed:
    """A tag on a page: lower-left corner of its quiet zone [mm from the page's lower left]."""

    tag: TagSpec
    role: str
    x_mm: float
    y_mm: float
    side_mm: float  # the quiet zone's side


def tag_image(layout: Layout, tag: TagSpec) -> np.ndarray:
    """(n, n) uint8 cells of the tag with its one-cell white quiet zone (0 black, 255 white)."""
    cv2 = _cv.cv2()
    info = layout.family_info
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, info.opencv_name))
    bits = cv2.aruco.generateImageMarker(dictionary, tag.id, info.cells, borderBits=1)
    img = np.full((info.cells + 2, info.cells + 2), 255, dtype=np.uint8)
    img[1:-1, 1:-1] = bits
    return img


def place(layout: Layout, page_mm: tuple[float, float] = A4_MM) -> list[list[Placed]]:
    """Tags in reading order, packed in rows onto pages of ``page_mm`` (width, height)."""
    w, h = page_mm
    cells = layout.family_info.cells
    roles = [("desk", t) for t in layout.desk] + [("robot", layout.robot)]
    roles += [("sheet", t) for t in layout.sheet]
    pages: list[list[Placed]] = [[]]
    x, top = MARGIN_MM, h - MARGIN_MM
    row_h = 0.0
    for role, tag in roles:
        side = tag.size * 1000.0 * (cells + 2) / cells
        if side > w - 2 * MARGIN_MM or side + LABEL_MM > h - 2 * MARGIN_MM - BAR_SPACE_MM:
            raise InvalidValueError(
                f"markers tag {tag.id}.size", tag.size, "a tag that fits on an A4 page"
            )
        if x + side > w - MARGIN_MM:
            x, top = MARGIN_MM, top - row_h - GAP_MM
            row_h = 0.0
        if top - side - LABEL_MM < MARGIN_MM + BAR_SPACE_MM:
            pages.append([])
            x, top, row_h = MARGIN_MM, h - MARGIN_MM, 0.0
        pages[-1].append(Placed(tag, role, x, top - side, side))
        x += side + GAP_MM
        row_h = max(row_h, side + LABEL_MM)
    return pages


def write_markers(layout: Layout, path: str | Path, dpi: int = 600) -> list[Path]:
    """Write the printout; returns the files written (one PDF, or one PNG per page).

    Raises:
        InvalidValueError: an unsupported suffix, a tag larger than a page, an unwritable path.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in SUFFIXES:
        raise InvalidValueError("-o", str(p), f"a file name ending in {' or '.join(SUFFIXES)}")
    pages = place(layout)
    if suffix == ".png":
        check_png_pixels(len(pages), dpi)
    targets = [p] if suffix == ".pdf" else [_page_path(p, n) for n in range(len(pages))]
    for target in targets:
        check_output_file(target, "-o")
    try:
        # Every file is written to a temporary file and renamed only when all are complete:
        # an error or Ctrl-C half-way leaves the old files as they were (not a PDF of 16 of 27
        # pages that looks complete). Pages are drawn one at a time (the memory of one page).
        with ExitStack() as stack:
            tmps = [stack.enter_context(atomic_path(t)) for t in targets]
            if suffix == ".pdf":
                with PdfPages(tmps[0]) as pdf:
                    for n, page in enumerate(pages):
                        fig = _page(plt, layout, page, n + 1, len(pages))
                        try:
                            pdf.savefig(fig)
                        finally:
                            plt.close(fig)
            else:
                for n, page in enumerate(pages):
                    fig = _page(plt, layout, page, n + 1, len(pages))
                    try:
                        fig.savefig(tmps[n], dpi=dpi, format="png")
                    finally:
                        plt.close(fig)
    except OSError as exc:
        raise InvalidValueError(
            "-o", str(p), f"a writable file path ({exc.strerror or exc})"
        ) from None
    return targets


def _page_path(p: Path, n: int) -> Path:
    return p if n == 0 else p.with_name(f"{p.stem}-{n + 1}{p.suffix}")


def check_png_pixels(pages: int, dpi: float) -> None:
    """Refuse a PNG printout of more than MAX_PNG_PIXELS pixels in all (pages x A4 at dpi)."""
    w, h = (round(mm / 25.4 * dpi) for mm in A4_MM)
    total = pages * w * h
    if total > MAX_PNG_PIXELS:
        most = max(50, int((MAX_PNG_PIXELS / pages / (A4_MM[0] * A4_MM[1] / 25.4**2)) ** 0.5))
        raise InvalidValueError(
            "--dpi",
            dpi,
            f"a resolution giving at most {MAX_PNG_PIXELS / 1e9:g} gigapixels in all for "
            f"{pages} A4 pages (at most {most} dpi; or write a .pdf, which has no resolution)",
        )


def _page(plt: Any, layout: Layout, page: list[Placed], number: int, count: int) -> Any:
    w, h = A4_MM
    fig = plt.figure(figsize=(w / 25.4, h / 25.4))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0.0, w)
    ax.set_ylim(0.0, h)
    ax.set_aspect("equal")
    ax.axis("off")
    for item in page:
        img = tag_image(layout, item.tag)
        x0, y0, s = item.x_mm, item.y_mm, item.side_mm
        ax.imshow(
            img,
            cmap="gray",
            vmin=0,
            vmax=255,
            interpolation="none",
            extent=(x0, x0 + s, y0, y0 + s),
        )
        ax.add_patch(plt.Rectangle((x0, y0), s, s, fill=False, lw=0.3, ec="0.6"))
        label = f"id {item.tag.id}  {item.role}  {item.tag.size * 1000:.1f} mm"
        ax.text(x0, y0 - 1.5, label, fontsize=6.5, va="top", ha="left")
    # the scale bar: 100 mm, ticks every 10 mm
    x0, y0 = MARGIN_MM, MARGIN_MM + 4.0
    ax.add_patch(plt.Rectangle((x0, y0), BAR_MM, 1.5, color="black", lw=0))
    for k in range(11):
        ax.plot([x0 + 10 * k] * 2, [y0, y0 + (4.0 if k % 5 == 0 else 2.5)], color="black", lw=0.5)
    ax.text(
        x0,
        y0 - 1.5,
        "100 mm: print at 100 % (no 'fit to page'), check with a ruler",
        fontsize=6.5,
        va="top",
    )
    ax.text(
        w - MARGIN_MM,
        y0 - 1.5,
        f"{layout.family}  page {number}/{count}",
        fontsize=6.5,
        va="top",
        ha="right",
    )
    return fig
