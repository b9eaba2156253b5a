//! The control socket's server: accepts loopback connections on the run's tokio runtime and
//! turns request lines into [`Handle::execute`] calls.
//!
//! Everything is bounded: [`MAX_CONNECTIONS`] at once, [`MAX_LINE`] bytes per line, [`IDLE`]
//! between lines. A line that is not a request (bad JSON, too long, unknown verb) or carries a
//! wrong token gets one error line and the connection is closed; nothing a peer sends can panic
//! the orchestrator.

use std::sync::Arc;

use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Semaphore;

use super::{ErrorCode, Handle, Request, Response, IDLE, MAX_CONNECTIONS, MAX_LINE};

/// Serves `listener` until the task is aborted.
pub(super) async fn serve(listener: TcpListener, handle: Handle) {
    let slots = Arc::new(Semaphore::new(MAX_CONNECTIONS));
    loop {
        let (mut stream, peer) = match listener.accept().await {
            Ok(accepted) => accepted,
            Err(error) => {
                // Out of descriptors, for instance: wait a little rather than spin.
                tracing::warn!(%error, "control socket: accept failed");
                tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                continue;
            }
        };
        let Ok(slot) = Arc::clone(&slots).try_acquire_owned() else {
            tokio::spawn(async move {
                let _ = write_response(&mut stream, &Response::failed(ErrorCode::Busy, "too many control connections")).await;
            });
            continue;
        };
        let handle = handle.clone();
        tokio::spawn(async move {
            if let Err(error) = connection(stream, &handle).await {
                tracing::debug!(%peer, %error, "control connection ended");
            }
            drop(slot);
        });
    }
}

async fn connection(stream: TcpStream, handle: &Handle) -> std::io::Result<()> {
    let (read, mut write) = stream.into_split();
    let mut reader = BufReader::new(read);
    let mut line = Vec::with_capacity(256);
    loop {
        line.clear();
        let read = tokio::time::timeout(IDLE, (&mut reader).take(MAX_LINE as u64).read_until(b'\n', &mut line)).await;
        let n = match read {
            Ok(result) => result?,
            Err(_) => {
                write_response(&mut write, &Response::failed(ErrorCode::Malformed, "idle for too long")).await?;
                return Ok(());
            }
        };
        if n == 0 {
            return Ok(());
        }
        if line.last() != Some(&b'\n') {
            let why =
                if n >= MAX_LINE { format!("request longer than {MAX_LINE} bytes") } else { "request without a final newline".into() };
            write_response(&mut write, &Response::failed(ErrorCode::Malformed, why)).await?;
            return Ok(());
        }
        let request: Request = match serde_json::from_slice(&line) {
            Ok(request) => request,
            Err(error) => {
                write_response(&mut write, &Response::failed(ErrorCode::Malformed, format!("not a request: {error}"))).await?;
                return Ok(());
            }
        };
        if !handle.token_matches(&request.token) {
            write_response(&mut write, &Response::failed(ErrorCode::Token, "token mismatch: this is not the run of that control.json"))
                .await?;
            return Ok(());
        }
        let verb = match request.verb() {
            Ok(verb) => verb,
            Err(why) => {
                write_response(&mut write, &Response::failed(ErrorCode::Malformed, why)).await?;
                return Ok(());
            }
        };
        let answering = handle.answering();
        let response = handle.execute(verb).await;
        write_response(&mut write, &response).await?;
        drop(answering);
    }
}

async fn write_response(write: &mut (impl AsyncWriteExt + Unpin), response: &Response) -> std::io::Result<()> {
    let mut text = serde_json::to_string(response).unwrap_or_else(|_| r#"{"ok":false,"error":"unserialisable response"}"#.to_owned());
    text.push('\n');
    write.write_all(text.as_bytes()).await?;
    write.flush().await
}
