r"""What goes into a page dresser writes, made safe against the names and text it shows.

Pages show file names, group names and batch cells that come from files nobody vetted, and colleagues open them.
Three rules keep such text from running as code in the reader's browser:

* links: only a relative file path becomes a link, percent-encoded (:func:`file_link`); anything else is text;
* data: JSON in a ``<script type="application/json">`` block cannot end or open an element (:func:`script_json`);
* policy: every page carries a Content-Security-Policy that forbids any request and runs only the page's own inline
  scripts, named by their SHA-256 (:func:`content_security_policy`, :func:`csp_meta`), so even markup that slipped
  through would not run.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import os
import re
from urllib.parse import quote

__all__ = ["relative_href", "file_link", "script_json", "raw_text_element", "content_security_policy", "csp_meta"]

# control characters: a URL parser drops tabs and newlines anywhere and strips the others at the ends, so a name
# holding them does not mean what it shows
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def relative_href(target):
    r"""The ``href`` for a link to ``target``, a file path relative to the page, or None where it is not one.

    A link target must be a relative path: not empty, no control character, no backslash (a Windows separator or
    drive), not absolute (``/x``) or protocol-relative (``//host/x``), and no ``:`` in its first segment (a scheme:
    ``javascript:``, ``data:``, ``file:``, ``C:``). The path is percent-encoded (only ``/`` kept), so a ``:``, ``#``
    or ``?`` further on stays part of the file name instead of becoming a scheme, a fragment or a query.

    >>> relative_href("hair/a b#1?.obj.html")
    'hair/a%20b%231%3F.obj.html'
    >>> relative_href("../out/x.html")
    '../out/x.html'
    >>> [relative_href(t) for t in ("javascript:alert(1)//x.obj", " JaVaScRiPt:x", "//evil/x", "/abs/x", "C:\\x")]
    [None, None, None, None, None]
    """
    target = os.fspath(target)
    if not isinstance(target, str) or not target or "\\" in target or _CONTROL.search(target):
        return None
    if target.lstrip().startswith("/") or ":" in target.split("/", 1)[0]:
        return None
    # surrogateescape: a name that was not UTF-8 on disk links to the same bytes
    return quote(target, safe="/", errors="surrogateescape")


def file_link(target, text=None):
    """HTML for ``text`` (default: ``target``) linking to the relative file path ``target``; where ``target`` is
    not a relative path (:func:`relative_href`) the text is shown, escaped, without a link.

    >>> file_link("r/x #2.html", "x <2>")
    '<a href="r/x%20%232.html">x &lt;2&gt;</a>'
    >>> file_link("javascript:alert(1)//x.obj")
    'javascript:alert(1)//x.obj'
    """
    shown = html.escape(os.fspath(target) if text is None else str(text))
    href = relative_href(target)
    return shown if href is None else f'<a href="{html.escape(href)}">{shown}</a>'


_SCRIPT_JSON = str.maketrans({"<": "\\u003c", ">": "\\u003e", "&": "\\u0026", "\u2028": "\\u2028",
                              "\u2029": "\\u2029"})


def script_json(value):
    r"""Compact, sorted JSON of ``value`` for a ``<script type="application/json">`` block.

    ``<``, ``>``, ``&``, U+2028 and U+2029 are written as ``\u`` escapes (they occur only inside JSON strings, so
    ``JSON.parse`` gives the same data back): no ``</script>`` can end the block and no ``<!--`` with ``<script``
    can put the HTML parser into the state that swallows the page's own scripts after it.

    >>> script_json({"name": "</script><!--<script>&"})
    '{"name":"\\u003c/script\\u003e\\u003c!--\\u003cscript\\u003e\\u0026"}'
    """
    return json.dumps(value, separators=(",", ":"), sort_keys=True).translate(_SCRIPT_JSON)


def raw_text_element(tag, text):
    """``<tag>text</tag>`` for dresser's own inline ``script`` or ``style`` text, refused (ValueError) where the text
    would end the element early or open an HTML comment inside it (its hash would then name other text)."""
    lower = text.lower()
    for bad in (f"</{tag}", "<!--"):
        if bad in lower:
            raise ValueError(f"inline <{tag}> text holds {bad!r}: it would not reach the browser as written")
    if "\r" in text:
        raise ValueError(f"inline <{tag}> text holds a carriage return: the browser would hash other text")
    return f"<{tag}>{text}</{tag}>"


def _hashes(texts):
    return " ".join(f"'sha256-{base64.b64encode(hashlib.sha256(t.encode('utf-8')).digest()).decode('ascii')}'"
                    for t in texts)


def content_security_policy(scripts=(), styles=(), style_attributes=False):
    """The Content-Security-Policy of a page whose inline ``<script>`` elements hold exactly the texts ``scripts``
    and whose ``<style>`` elements hold ``styles`` (the JSON data block is data, never run, and is not listed).

    Nothing may be fetched (``default-src 'none'``; pictures only as ``data:``), no ``<base>`` or form may send the
    reader elsewhere, and only the listed scripts run, each named by the SHA-256 of its text: a ``<script>`` or an
    event handler smuggled into the page would not run. With no script, ``script-src 'none'``.
    ``style_attributes``: the page uses ``style="..."`` attributes, which only ``'unsafe-inline'`` allows.

    >>> content_security_policy()
    "default-src 'none'; script-src 'none'; style-src 'none'; img-src data:; base-uri 'none'; form-action 'none'"
    >>> content_security_policy(scripts=["1"])[:76]
    "default-src 'none'; script-src 'sha256-a4ayc/80/OGda4BO/1o/V0etpOqiLx1JwB5S3"
    """
    script_src = _hashes(scripts) if scripts else "'none'"
    if style_attributes:
        style_src = "'unsafe-inline'"
    else:
        style_src = _hashes(styles) if styles else "'none'"
    return (f"default-src 'none'; script-src {script_src}; style-src {style_src}; img-src data:; "
            "base-uri 'none'; form-action 'none'")


def csp_meta(scripts=(), styles=(), style_attributes=False):
    """The ``<meta http-equiv="Content-Security-Policy">`` element of :func:`content_security_policy`; put it first
    in ``<head>``, before anything it governs."""
    # the attribute is in double quotes: the policy's single quotes stay as they are, readable in the page source
    policy = html.escape(content_security_policy(scripts, styles, style_attributes), quote=False)
    policy = policy.replace('"', "&quot;")
    return f'<meta http-equiv="Content-Security-Policy" content="{policy}">'
