//! The live view's WebSocket server: accepts clients offering `foxglove.websocket.v1`, gives each
//! a bounded queue of frames and a task that writes it to the socket and reads the client's ops.
//! The node's loop only ever offers frames to the queues ([`Hub::message`], [`Hub::time`]): a
//! full queue drops the frame, counted per client and topic, so a slow viewer never slows the
//! run.

use super::protocol::{self, Channel, Session};
use futures::{SinkExt, StreamExt};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc::{self, error::TrySendError};
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::{HeaderValue, StatusCode};
use tokio_tungstenite::tungstenite::Message;

/// What the drops of frames that are not a topic's message are counted under.
pub const TIME_FRAMES: &str = "(time)";
pub const STATUS_FRAMES: &str = "(status)";

/// One connected (or gone) client, as its report says.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ClientReport {
    pub peer: String,
    /// Frames queued for it (messages and time).
    pub sent: u64,
    /// Frames dropped on a full queue, per topic ([`TIME_FRAMES`] for time frames).
    pub dropped: BTreeMap<String, u64>,
    pub subscriptions: usize,
    pub connected: bool,
}

struct Client {
    session: Session,
    tx: Option<mpsc::Sender<Message>>,
    report: ClientReport,
}

impl Client {
    /// Offers `m` to the queue; a full one drops it, counted under `topic`.
    fn offer(&mut self, m: Message, topic: &str) {
        let Some(tx) = &self.tx else { return };
        match tx.try_send(m) {
            Ok(()) => self.report.sent += 1,
            Err(TrySendError::Full(_)) => *self.report.dropped.entry(topic.to_string()).or_default() += 1,
            Err(TrySendError::Closed(_)) => self.tx = None,
        }
    }
}

/// The clients and the channels they can subscribe to.
pub struct Hub {
    pub channels: Vec<Channel>,
    hello: Vec<String>,
    queue: usize,
    clients: Mutex<Vec<Client>>,
    tasks: Mutex<Vec<tokio::task::JoinHandle<()>>>,
}

impl Hub {
    /// A hub for `channels`, greeting every client with `server_info`; each client's queue
    /// holds `queue` frames.
    pub fn new(channels: Vec<Channel>, server_info: String, queue: usize) -> Arc<Hub> {
        let hello = vec![server_info, protocol::advertise(&channels)];
        Arc::new(Hub {
            channels,
            hello,
            queue: queue.max(1),
            clients: Mutex::new(Vec::new()),
            tasks: Mutex::new(Vec::new()),
        })
    }

    /// Offers a message of channel `channel` (`topic`), stamped `t_ns`, to every client
    /// subscribed to it.
    pub fn message(&self, channel: u32, topic: &str, t_ns: u64, payload: &[u8]) {
        for c in self.clients.lock().unwrap().iter_mut() {
            if let Some(sub) = c.session.subscription(channel) {
                c.offer(Message::Binary(protocol::message_data(sub, t_ns, payload)), topic);
            }
        }
    }

    /// Offers a Time frame to every client.
    pub fn time(&self, t_ns: u64) {
        let frame = protocol::time(t_ns);
        for c in self.clients.lock().unwrap().iter_mut() {
            c.offer(Message::Binary(frame.clone()), TIME_FRAMES);
        }
    }

    /// Every client's report, in the order they came.
    pub fn reports(&self) -> Vec<ClientReport> {
        self.clients
            .lock()
            .unwrap()
            .iter()
            .map(|c| ClientReport {
                subscriptions: c.session.len(),
                ..c.report.clone()
            })
            .collect()
    }

    /// The end of the run: every queue is closed (its task sends what it holds, then a Close);
    /// waits at most `linger` for the tasks, then ends the rest.
    pub async fn finish(&self, linger: std::time::Duration) {
        for c in self.clients.lock().unwrap().iter_mut() {
            c.tx = None;
        }
        let tasks = std::mem::take(&mut *self.tasks.lock().unwrap());
        let deadline = tokio::time::Instant::now() + linger;
        for mut t in tasks {
            if tokio::time::timeout_at(deadline, &mut t).await.is_err() {
                t.abort();
            }
        }
    }

    fn join(&self, peer: SocketAddr) -> (usize, mpsc::Receiver<Message>) {
        let (tx, rx) = mpsc::channel(self.queue + self.hello.len());
        for h in &self.hello {
            let _ = tx.try_send(Message::Text(h.clone()));
        }
        let mut clients = self.clients.lock().unwrap();
        clients.push(Client {
            session: Session::default(),
            tx: Some(tx),
            report: ClientReport {
                peer: peer.to_string(),
                connected: true,
                ..Default::default()
            },
        });
        (clients.len() - 1, rx)
    }

    fn leave(&self, id: usize, why: &str) {
        let mut clients = self.clients.lock().unwrap();
        let c = &mut clients[id];
        c.tx = None;
        c.report.connected = false;
        let dropped: u64 = c.report.dropped.values().sum();
        tracing::info!(peer = %c.report.peer, sent = c.report.sent, dropped, "live view client left: {why}");
    }

    /// A text op of client `id`: applied to its session, the status replies queued.
    fn text(&self, id: usize, text: &str) {
        let mut clients = self.clients.lock().unwrap();
        let c = &mut clients[id];
        for s in c.session.handle_text(text, &self.channels) {
            tracing::warn!(peer = %c.report.peer, "live view client: {s}");
            c.offer(Message::Text(s), STATUS_FRAMES);
        }
    }

    fn reply(&self, id: usize, status: String) {
        let mut clients = self.clients.lock().unwrap();
        let c = &mut clients[id];
        tracing::warn!(peer = %c.report.peer, "live view client: {status}");
        c.offer(Message::Text(status), STATUS_FRAMES);
    }
}

/// Accepts clients on `listener` until the node ends; each gets its task.
pub async fn accept(hub: Arc<Hub>, listener: TcpListener) {
    loop {
        match listener.accept().await {
            Ok((stream, peer)) => {
                let _ = stream.set_nodelay(true);
                let t = tokio::spawn(serve(hub.clone(), stream, peer));
                hub.tasks.lock().unwrap().push(t);
            }
            Err(e) => {
                tracing::warn!("live view: accept failed: {e}");
                tokio::time::sleep(std::time::Duration::from_millis(100)).await;
            }
        }
    }
}

/// The handshake's check: the client must offer the subprotocol, which the reply selects.
#[allow(clippy::result_large_err)] // tungstenite's callback type
fn select_subprotocol(req: &Request, mut resp: Response) -> Result<Response, ErrorResponse> {
    let offered = req
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim() == protocol::SUBPROTOCOL);
    if !offered {
        let mut e = ErrorResponse::new(Some(format!(
            "this is a Foxglove WebSocket server: offer the subprotocol {} (Sec-WebSocket-Protocol)\n",
            protocol::SUBPROTOCOL
        )));
        *e.status_mut() = StatusCode::BAD_REQUEST;
        return Err(e);
    }
    resp.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_static(protocol::SUBPROTOCOL),
    );
    Ok(resp)
}

/// Writes `first` and what else is queued (at most a batch), then flushes.
async fn write_batch<S>(sink: &mut S, rx: &mut mpsc::Receiver<Message>, first: Message) -> Result<(), S::Error>
where
    S: futures::Sink<Message> + Unpin,
{
    const BATCH: usize = 256;
    sink.feed(first).await?;
    for _ in 1..BATCH {
        match rx.try_recv() {
            Ok(m) => sink.feed(m).await?,
            Err(_) => break,
        }
    }
    sink.flush().await
}

/// One client: its queue to the socket, its ops from it.
async fn serve(hub: Arc<Hub>, stream: TcpStream, peer: SocketAddr) {
    let ws = match tokio_tungstenite::accept_hdr_async(stream, select_subprotocol).await {
        Ok(ws) => ws,
        Err(e) => {
            tracing::warn!(%peer, "live view: handshake refused: {e}");
            return;
        }
    };
    tracing::info!(%peer, "live view client connected");
    let (id, mut rx) = hub.join(peer);
    let (mut sink, mut source) = ws.split();
    let why = loop {
        tokio::select! {
            m = rx.recv() => match m {
                Some(m) => if let Err(e) = write_batch(&mut sink, &mut rx, m).await { break format!("cannot write: {e}") },
                None => {
                    // the run is over: what was queued is sent
                    let _ = sink.send(Message::Close(None)).await;
                    break "the run is over".to_string();
                }
            },
            inc = source.next() => match inc {
                Some(Ok(Message::Text(t))) => hub.text(id, &t),
                Some(Ok(Message::Binary(b))) => hub.reply(id, protocol::binary_refused(b.len())),
                Some(Ok(Message::Close(c))) => break format!("it closed ({c:?})"),
                Some(Err(e)) => break format!("cannot read: {e}"),
                None => break "it went away".to_string(),
                Some(Ok(_)) => {} // ping, pong: tungstenite answers
            },
        }
    };
    hub.leave(id, &why);
}
