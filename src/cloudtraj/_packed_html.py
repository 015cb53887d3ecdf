"""Plotly pages that carry plotly.js and their figure gzipped (base64) in the page and
unpack them in the browser (``DecompressionStream``): the plan viewer
(:mod:`cloudtraj.report.viewer`) and the scan preview (:mod:`cloudtraj.scan.preview`).
A page is about 2.6 MB instead of 4.8 MB of plotly.js alone, and the same bytes for the
same figure (no time stamp in the gzip stream)."""

from __future__ import annotations

import base64
import functools
import gzip

__all__ = ["UNPACK_JS", "pack_text", "plotly_bundle"]

#: the page's ``unpack(packed)``: base64 of gzip -> text (inside an async function)
UNPACK_JS = """    async function unpack(packed) {  // base64 of gzip -> text
        const raw = atob(packed);
        const bytes = new Uint8Array(raw.length);
        for (let i = 0; i < raw.length; i++) { bytes[i] = raw.charCodeAt(i); }
        const s = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
        return await new Response(s).text();
    }"""


def pack_text(text: str) -> str:
    """``text`` gzipped (level 9, no mtime: the same bytes for the same text), base64."""
    packed = gzip.compress(text.encode("utf-8"), compresslevel=9, mtime=0)
    return base64.b64encode(packed).decode("ascii")


@functools.lru_cache(maxsize=1)
def plotly_bundle() -> str:
    """plotly.min.js of the installed plotly, packed (:func:`pack_text`)."""
    from plotly.offline import get_plotlyjs

    return pack_text(get_plotlyjs())
