//! The live view of a coverage, formation or partition run (`orchestrator run|demo --view`): one
//! HTML page per mission embedded in the binary, fed by server-sent events, served by one axum server on
//! the run's own tokio runtime. The server, its guards, the event stream and the control path
//! are the mission's own in nothing: only the picture ([`picture::Picture`]: [`state`] for
//! coverage, [`formation`] for formation, [`partition`] for a partition run's fleet part) and the
//! page it picks differ.
//!
//! What it draws comes only from the trace records the follow loop makes, every one of them
//! whatever `--trace` writes to `trace.jsonl` ([`state::ViewState`], folded through the trace
//! sink's tap), so every coverage algorithm is
//! shown and the page never shows what the trace does not say. The follow loop pays one short
//! mutex lock per record; each event stream reads the state at [`FRAME_EVERY`] and sends what is
//! new for it. A browser that reads slowly is simply polled less often (its stream is not
//! advanced while its socket is full, and the ticks it missed are skipped, not queued), so it
//! drops frames and never slows the fleet.
//!
//! Guarding: the view listens on loopback only; every request must carry the run's token in
//! its query (`?token=`), else 401; its `Host` must be a loopback name with the view's own port
//! and an `Origin`, if sent, the view's own origin, else 403, so neither another local page nor a
//! DNS-rebinding site can use the kill button. The kill button posts to `/api/kill`, the pause
//! and resume buttons to `/api/pause` and `/api/resume`; each goes through the control path
//! ([`crate::control`]) like `orchestrator kill`, `pause` and `resume`.

pub mod formation;
pub mod partition;
pub mod picture;
pub mod replay;
pub mod state;

use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context};
use axum::extract::{RawQuery, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::sse::{Event, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use tokio::sync::Notify;

use crate::control::{Handle, Verb};
use state::Cursor;

/// How often an event stream sends a frame (10 Hz).
pub const FRAME_EVERY: Duration = Duration::from_millis(100);
/// How long the end of a run waits for the open streams to send their last frame.
pub const FINAL_FRAME_PATIENCE: Duration = Duration::from_secs(1);
/// Event streams served at once; one more gets 503.
pub const MAX_STREAMS: usize = 8;

/// The coverage page, embedded so nothing is fetched at run time.
const PAGE: &str = include_str!("page.html");
/// The formation page, the same way.
const FORMATION_PAGE: &str = include_str!("formation.html");
/// The partition page, the same way.
const PARTITION_PAGE: &str = include_str!("partition.html");

/// `run`/`demo` flags of the live view.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ViewFlags {
    /// Serve a live view of the run in a browser (the URL, with its token, is printed and
    /// written to DIR/view.url).
    #[arg(long)]
    pub view: bool,
    /// The view's address; loopback only (default 127.0.0.1:0, an ephemeral port).
    #[arg(long, value_name = "ADDR", requires = "view")]
    pub view_addr: Option<SocketAddr>,
}

impl ViewFlags {
    /// The address to serve on, if the view is asked for; a non-loopback address is an error.
    pub fn address(&self) -> anyhow::Result<Option<SocketAddr>> {
        if !self.view {
            return Ok(None);
        }
        let addr = self.view_addr.unwrap_or_else(|| SocketAddr::from(([127, 0, 0, 1], 0)));
        if !addr.ip().is_loopback() {
            bail!("--view-addr {addr} is not a loopback address; the view serves this host only");
        }
        Ok(Some(addr))
    }
}

/// A running view server.
#[derive(Debug)]
pub(crate) struct ViewServer {
    /// `http://127.0.0.1:PORT/?token=T`.
    pub(crate) url: String,
    task: tokio::task::JoinHandle<()>,
    streams: Arc<AtomicUsize>,
    ended: Arc<Notify>,
}

impl ViewServer {
    /// Wakes every open stream for its last frame (the run has been marked ended) and waits, at
    /// most [`FINAL_FRAME_PATIENCE`], until each has sent it.
    pub(crate) async fn drain(&self) {
        self.ended.notify_waiters();
        let deadline = tokio::time::Instant::now() + FINAL_FRAME_PATIENCE;
        while self.streams.load(Ordering::SeqCst) > 0 && tokio::time::Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
}

impl Drop for ViewServer {
    fn drop(&mut self) {
        self.task.abort();
    }
}

#[derive(Debug, Clone)]
struct Ctx {
    handle: Handle,
    port: u16,
    streams: Arc<AtomicUsize>,
    ended: Arc<Notify>,
}

/// Binds `addr` and serves the view on the current runtime.
pub(crate) async fn serve(addr: SocketAddr, handle: Handle) -> anyhow::Result<ViewServer> {
    let listener = tokio::net::TcpListener::bind(addr).await.with_context(|| format!("binding the view on {addr}"))?;
    let local = listener.local_addr().context("reading the view's address")?;
    let streams = Arc::new(AtomicUsize::new(0));
    let ended = Arc::new(Notify::new());
    let ctx = Ctx { handle: handle.clone(), port: local.port(), streams: Arc::clone(&streams), ended: Arc::clone(&ended) };
    let router = Router::new()
        .route("/", get(index))
        .route("/events", get(events))
        .route("/api/status", get(status))
        .route("/api/kill", post(kill))
        .route("/api/pause", post(pause))
        .route("/api/resume", post(resume))
        .route("/api/seek", post(seek))
        .with_state(ctx);
    let task = tokio::spawn(async move {
        if let Err(error) = axum::serve(listener, router).await {
            tracing::warn!(%error, "the live view stopped");
        }
    });
    let host = if local.is_ipv6() { format!("[{}]", local.ip()) } else { local.ip().to_string() };
    let url = format!("http://{host}:{}/?token={}", local.port(), handle.token());
    Ok(ViewServer { url, task, streams, ended })
}

/// The value of `key` in a query string (tokens and ranks need no percent-decoding).
fn query_value<'a>(query: &'a Option<String>, key: &str) -> Option<&'a str> {
    query.as_deref()?.split('&').find_map(|pair| pair.strip_prefix(key)?.strip_prefix('='))
}

/// Whether `host` (a `Host` header or an origin's authority) names this server on loopback.
fn own_authority(host: &str, port: u16) -> bool {
    let host = host.to_ascii_lowercase();
    ["127.0.0.1", "localhost", "[::1]"].iter().any(|name| host == format!("{name}:{port}"))
}

/// 403 for a foreign `Host` or `Origin`, 401 without the run's token.
fn guard(ctx: &Ctx, headers: &HeaderMap, query: &Option<String>) -> Result<(), Response> {
    let forbidden = |why: &'static str| (StatusCode::FORBIDDEN, why).into_response();
    let host = headers.get(header::HOST).and_then(|h| h.to_str().ok());
    if !host.is_some_and(|h| own_authority(h, ctx.port)) {
        return Err(forbidden("forbidden: the Host header does not name this loopback server\n"));
    }
    if let Some(origin) = headers.get(header::ORIGIN) {
        let own = origin.to_str().ok().and_then(|o| o.strip_prefix("http://")).is_some_and(|o| own_authority(o, ctx.port));
        if !own {
            return Err(forbidden("forbidden: requests from another origin are refused\n"));
        }
    }
    if !query_value(query, "token").is_some_and(|t| ctx.handle.token_matches(t)) {
        return Err((StatusCode::UNAUTHORIZED, "unauthorized: the URL needs this run's token (see DIR/view.url)\n").into_response());
    }
    Ok(())
}

/// Headers every answer carries: no caching, and no framing by other pages.
fn private(mut response: Response) -> Response {
    let headers = response.headers_mut();
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    headers.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    headers.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    response
}

async fn index(State(ctx): State<Ctx>, headers: HeaderMap, RawQuery(query): RawQuery) -> Response {
    if let Err(refused) = guard(&ctx, &headers, &query) {
        return refused;
    }
    let page = match ctx.handle.state().lock().mission() {
        "formation" => FORMATION_PAGE,
        "partition" => PARTITION_PAGE,
        _ => PAGE,
    };
    let mut response = page.into_response();
    response.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static("text/html; charset=utf-8"));
    response.headers_mut().insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static("default-src 'self'; script-src 'unsafe-inline'; style-src 'unsafe-inline'"),
    );
    private(response)
}

/// A control verb from the page: the request is checked first (token, Host, Origin), then
/// `verb` reads its arguments from the query, then the run answers it.
async fn answer(ctx: &Ctx, headers: &HeaderMap, query: &Option<String>, verb: impl FnOnce() -> Result<Verb, Response>) -> Response {
    if let Err(refused) = guard(ctx, headers, query) {
        return refused;
    }
    match verb() {
        Ok(verb) => private(axum_json(&ctx.handle.execute(verb).await)),
        Err(bad_request) => bad_request,
    }
}

async fn status(State(ctx): State<Ctx>, headers: HeaderMap, RawQuery(query): RawQuery) -> Response {
    answer(&ctx, &headers, &query, || Ok(Verb::Status)).await
}

async fn kill(State(ctx): State<Ctx>, headers: HeaderMap, RawQuery(query): RawQuery) -> Response {
    answer(&ctx, &headers, &query, || match query_value(&query, "rank").and_then(|r| r.parse::<u16>().ok()) {
        Some(rank) => Ok(Verb::Kill(coord::coverage::Rank(rank))),
        None => Err((StatusCode::BAD_REQUEST, "kill needs ?rank=R\n").into_response()),
    })
    .await
}

async fn pause(State(ctx): State<Ctx>, headers: HeaderMap, RawQuery(query): RawQuery) -> Response {
    answer(&ctx, &headers, &query, || Ok(Verb::Pause)).await
}

async fn resume(State(ctx): State<Ctx>, headers: HeaderMap, RawQuery(query): RawQuery) -> Response {
    answer(&ctx, &headers, &query, || Ok(Verb::Resume)).await
}

async fn seek(State(ctx): State<Ctx>, headers: HeaderMap, RawQuery(query): RawQuery) -> Response {
    answer(&ctx, &headers, &query, || match query_value(&query, "iteration").and_then(|i| i.parse::<u64>().ok()) {
        Some(iteration) => Ok(Verb::Seek(iteration)),
        None => Err((StatusCode::BAD_REQUEST, "seek needs ?iteration=N\n").into_response()),
    })
    .await
}

fn axum_json(value: &impl serde::Serialize) -> Response {
    match serde_json::to_string(value) {
        Ok(text) => ([(header::CONTENT_TYPE, "application/json")], text).into_response(),
        Err(_) => StatusCode::INTERNAL_SERVER_ERROR.into_response(),
    }
}

/// Counts an open stream for as long as it lives.
#[derive(Debug)]
struct StreamSlot(Arc<AtomicUsize>);

impl Drop for StreamSlot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// One event stream's state.
#[derive(Debug)]
struct Stream {
    handle: Handle,
    cursor: Cursor,
    ticks: tokio::time::Interval,
    ended: Arc<Notify>,
    /// The picture's generation the last `init` was sent for (`None`: not sent yet).
    generation: Option<u64>,
    done: bool,
    _slot: StreamSlot,
}

async fn events(State(ctx): State<Ctx>, headers: HeaderMap, RawQuery(query): RawQuery) -> Response {
    if let Err(refused) = guard(&ctx, &headers, &query) {
        return refused;
    }
    if ctx.streams.fetch_add(1, Ordering::SeqCst) >= MAX_STREAMS {
        ctx.streams.fetch_sub(1, Ordering::SeqCst);
        return (StatusCode::SERVICE_UNAVAILABLE, "too many open views\n").into_response();
    }
    let mut ticks = tokio::time::interval(FRAME_EVERY);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let stream = Stream {
        handle: ctx.handle.clone(),
        cursor: Cursor::default(),
        ticks,
        ended: Arc::clone(&ctx.ended),
        generation: None,
        done: false,
        _slot: StreamSlot(Arc::clone(&ctx.streams)),
    };
    let events = futures_util::stream::unfold(stream, |mut stream| async move {
        if stream.done {
            return None;
        }
        // First, and again whenever the picture was rebuilt (a replay's seek): the map and the
        // team, after which the stream starts over.
        let (init, generation) = {
            let state = stream.handle.state().lock();
            let generation = state.generation();
            let init = (stream.generation != Some(generation)).then(|| state.init_json());
            (init, generation)
        };
        if let Some(init) = init {
            stream.generation = Some(generation);
            stream.cursor = Cursor::default();
            return Some((Ok::<Event, Infallible>(Event::default().event("init").data(init)), stream));
        }
        // The next tick, or at once when the run ends (a stream not waiting then sees the end
        // at its next tick).
        tokio::select! {
            _ = stream.ticks.tick() => {}
            _ = stream.ended.notified() => {}
        }
        let (data, caught_up, ended) = {
            let state = stream.handle.state().lock();
            let (data, caught_up) = state.frame_json(&mut stream.cursor);
            (data, caught_up, state.ended())
        };
        // The last frame of an ended run, unless it is still catching up.
        stream.done = ended && caught_up;
        Some((Ok(Event::default().event("frame").data(data)), stream))
    });
    private(Sse::new(events).into_response())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_names_with_the_own_port_are_own() {
        assert!(own_authority("127.0.0.1:8080", 8080));
        assert!(own_authority("LOCALHOST:8080", 8080));
        assert!(own_authority("[::1]:8080", 8080));
        assert!(!own_authority("127.0.0.1:8081", 8080));
        assert!(!own_authority("evil.example:8080", 8080));
        assert!(!own_authority("127.0.0.1", 8080));
    }

    #[test]
    fn query_values_are_found_by_exact_key() {
        let q = Some("token=abc&rank=3".to_owned());
        assert_eq!(query_value(&q, "token"), Some("abc"));
        assert_eq!(query_value(&q, "rank"), Some("3"));
        assert_eq!(query_value(&Some("xtoken=abc".into()), "token"), None);
        assert_eq!(query_value(&None, "token"), None);
    }

    #[test]
    fn the_view_refuses_other_hosts() {
        let flags = ViewFlags { view: true, view_addr: Some("0.0.0.0:0".parse().unwrap_or_else(|_| unreachable!())) };
        assert!(flags.address().is_err());
        assert_eq!(ViewFlags::default().address().ok().flatten(), None);
    }
}
