//! A cap on open connections, which tonic's builder does not have: the listener is not polled
//! while the cap is reached (new clients wait in the kernel's accept backlog), and each accepted
//! stream carries a permit that frees its place when hyper drops the connection.

use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll, ready};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tokio_stream::Stream;
use tokio_util::sync::PollSemaphore;
use tonic::transport::server::{Connected, TcpConnectInfo, TcpIncoming};

/// [`TcpIncoming`] admitting at most `max` connections at once.
#[derive(Debug)]
pub struct LimitedIncoming {
    inner: TcpIncoming,
    slots: PollSemaphore,
    // The permit taken for the next connection, held while the listener is polled.
    pending: Option<OwnedSemaphorePermit>,
    semaphore: Arc<Semaphore>,
}

/// An accepted TCP stream holding one of [`LimitedIncoming`]'s places until it is dropped.
#[derive(Debug)]
pub struct LimitedStream {
    io: TcpStream,
    _permit: OwnedSemaphorePermit,
}

impl LimitedIncoming {
    /// Wraps `inner`; `max` must be at least 1 (checked by the caller's configuration).
    pub fn new(inner: TcpIncoming, max: usize) -> Self {
        let semaphore = Arc::new(Semaphore::new(max));
        Self { inner, slots: PollSemaphore::new(Arc::clone(&semaphore)), pending: None, semaphore }
    }

    /// Connections open now.
    pub fn open(&self, max: usize) -> usize {
        max - self.semaphore.available_permits() - usize::from(self.pending.is_some())
    }
}

impl Stream for LimitedIncoming {
    type Item = io::Result<LimitedStream>;

    fn poll_next(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Self::Item>> {
        if self.pending.is_none() {
            match ready!(self.slots.poll_acquire(cx)) {
                Some(permit) => self.pending = Some(permit),
                // The semaphore is never closed; treat it as the end of the listener anyway.
                None => return Poll::Ready(None),
            }
        }
        match ready!(Pin::new(&mut self.inner).poll_next(cx)) {
            Some(Ok(io)) => {
                let permit = self.pending.take().expect("a permit was taken above");
                Poll::Ready(Some(Ok(LimitedStream { io, _permit: permit })))
            }
            // An accept error (e.g. EMFILE) keeps the permit for the next attempt.
            Some(Err(e)) => Poll::Ready(Some(Err(e))),
            None => Poll::Ready(None),
        }
    }
}

impl Connected for LimitedStream {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> Self::ConnectInfo {
        self.io.connect_info()
    }
}

impl AsyncRead for LimitedStream {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_read(cx, buf)
    }
}

impl AsyncWrite for LimitedStream {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.io).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.io).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use tokio::net::TcpListener;
    use tokio_stream::StreamExt;

    use super::*;

    #[tokio::test]
    async fn a_connection_past_the_cap_waits_until_one_closes() {
        let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let addr = listener.local_addr().expect("addr");
        let mut incoming = LimitedIncoming::new(TcpIncoming::from(listener), 2);
        let _c1 = TcpStream::connect(addr).await.expect("connect 1");
        let _c2 = TcpStream::connect(addr).await.expect("connect 2");
        let _c3 = TcpStream::connect(addr).await.expect("connect 3 (kernel backlog)");
        let a = incoming.next().await.expect("stream").expect("accepted 1");
        let _b = incoming.next().await.expect("stream").expect("accepted 2");
        assert_eq!(incoming.open(2), 2);
        // The third sits in the backlog: not accepted while two are open.
        let third = tokio::time::timeout(Duration::from_millis(200), incoming.next()).await;
        assert!(third.is_err(), "a third connection was accepted past the cap of 2");
        drop(a);
        let third = tokio::time::timeout(Duration::from_secs(5), incoming.next()).await;
        assert!(matches!(third, Ok(Some(Ok(_)))), "the third is accepted once one closed");
        assert_eq!(incoming.open(2), 2);
    }
}
