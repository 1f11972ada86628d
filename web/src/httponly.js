// HTTP-only viewing: start from an HLS playlist URL alone (behind nginx or a CDN, no
// WebSocket to fringecast). `?hls=PLAYLIST_URL` (absolute, or relative to this page), and
// optionally `&init=INIT_URL`; without it the init message is looked for where fringecast
// puts it (docs/streaming.md, "HLS origin"; docs/hls-publish.md):
//
// * `…/hls/{id}/index.m3u8` (a server, or a cache in front of one) → `…/streams/{id}/init.json`;
// * any other playlist (a published --hls-dir) → `init.json` beside it.
//
// The viewer then plays HLS only; frame capture times come from EXT-X-PROGRAM-DATE-TIME.

/** {playlist, init} URLs (absolute) from the page's query, or null when not in this mode. */
export function httpOnlyUrls(params, pageHref) {
  const hls = params.get('hls');
  if (!hls) return null;
  const playlist = new URL(hls, pageHref);
  let init;
  if (params.get('init')) {
    init = new URL(params.get('init'), pageHref);
  } else {
    const m = playlist.pathname.match(/^(.*)\/hls\/([^/]+)\/[^/]+\.m3u8$/);
    init = m ? new URL(`${m[1]}/streams/${m[2]}/init.json`, playlist) : new URL('init.json', playlist);
  }
  return { playlist: playlist.href, init: init.href };
}

/** The init message over HTTP, its `hls` made the absolute playlist URL. Throws with a reason. */
export async function fetchInit(urls, headers) {
  const r = await fetch(urls.init, { headers: headers || {} });
  if (!r.ok) throw new Error(`init message ${urls.init}: HTTP ${r.status}`);
  const init = await r.json();
  if (init.type !== 'init' || !init.encoding || !init.calibration) {
    throw new Error(`${urls.init} is not a fringecast init message`);
  }
  init.hls = urls.playlist;
  return init;
}
