//! What every fuzz target shares: an allocator that turns any single allocation above
//! [`CAP`] into a crash (so a length read from the input that would allocate gigabytes is found
//! as surely as a panic: libFuzzer's own `-malloc_limit_mb` needs a sanitizer's allocator,
//! which stable Rust does not link), a way to run the program's async readers on a byte slice
//! without a runtime, and a reader that hands its bytes over in pieces of the input's choosing,
//! as a socket does.

use std::alloc::{GlobalAlloc, Layout, System};
use std::pin::Pin;
use std::task::{Context, Poll};

/// The largest single allocation a target may make: 64 MiB. Every limit lams puts on what it
/// reads (a Kortex frame's 64 KiB, the consoles' frames, an LLM reply's body) is far below.
pub const CAP: usize = 64 << 20;

/// The global allocator of every target: the system's, refusing (by aborting, which libFuzzer
/// reports as a crash with the input that caused it) any allocation above [`CAP`].
pub struct Capped;

fn beyond_cap() -> ! {
    // No formatting here: it could allocate, inside the allocator.
    let msg = b"lams-fuzz: one allocation above the 64 MiB cap (a length taken from the input?)\n";
    unsafe {
        libc_write(2, msg.as_ptr(), msg.len());
    }
    std::process::abort()
}

unsafe extern "C" {
    #[link_name = "write"]
    fn libc_write(fd: i32, buf: *const u8, count: usize) -> isize;
}

unsafe impl GlobalAlloc for Capped {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > CAP {
            beyond_cap();
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() > CAP {
            beyond_cap();
        }
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > CAP {
            beyond_cap();
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Every target's first line: the capped allocator, and `fuzz_target!` in scope.
#[macro_export]
macro_rules! capped {
    () => {
        #[global_allocator]
        static ALLOC: $crate::Capped = $crate::Capped;
        use libfuzzer_sys::fuzz_target;
    };
}

/// Runs a future that reads only from memory to its end. Such a future never waits: one that
/// does is a bug of its own (it would hang on a quiet socket), and panics here.
pub fn now<F: Future>(fut: F) -> F::Output {
    let mut fut = std::pin::pin!(fut);
    let mut cx = Context::from_waker(std::task::Waker::noop());
    // A reader may yield once per piece; it never needs more polls than bytes plus one.
    for _ in 0..1_000_000 {
        if let Poll::Ready(out) = fut.as_mut().poll(&mut cx) {
            return out;
        }
    }
    panic!("a reader over memory never finished");
}

/// An `AsyncRead` over `bytes` that returns at most `piece` bytes per read (at least 1), the
/// way a socket splits a stream, so readers are fuzzed on short reads too.
pub struct Pieces<'a> {
    bytes: &'a [u8],
    piece: usize,
}

impl<'a> Pieces<'a> {
    /// The first byte of `data` sets the piece size (1 to 256); the rest is the stream.
    pub fn from_input(data: &'a [u8]) -> Pieces<'a> {
        match data.split_first() {
            Some((&p, rest)) => Pieces {
                bytes: rest,
                piece: p as usize + 1,
            },
            None => Pieces {
                bytes: &[],
                piece: 1,
            },
        }
    }
}

/// The blocking side: a device's file or a pipe, whose `read(2)` returns a piece.
impl std::io::Read for Pieces<'_> {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        let n = self.piece.min(out.len()).min(self.bytes.len());
        let (head, tail) = self.bytes.split_at(n);
        out[..n].copy_from_slice(head);
        self.bytes = tail;
        Ok(n)
    }
}

impl tokio::io::AsyncRead for Pieces<'_> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        _: &mut Context<'_>,
        buf: &mut tokio::io::ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let n = self.piece.min(buf.remaining()).min(self.bytes.len());
        let (head, tail) = self.bytes.split_at(n);
        buf.put_slice(head);
        self.bytes = tail;
        Poll::Ready(Ok(()))
    }
}
