//! Layer: resource (and the simulator). Device protocol codecs: pure
//! functions and incremental parsers for the three serial devices. No I/O,
//! no clocks, no threads: the drivers (client side) and the simulator's
//! device emulators (device side) feed them bytes and get values back. The
//! serial line they are fed from is `shared::serial` (feature `devices`).

#[cfg(feature = "fuzzing")]
pub mod fuzz;
#[cfg(feature = "nav200")]
pub mod nav200;
#[cfg(feature = "plc")]
pub mod plc;
#[cfg(feature = "scip")]
pub mod scip;

/// A tiny deterministic generator for the codecs' fuzz tests (no dev-dependency needed).
#[cfg(test)]
pub(crate) struct TestRng(u64);

#[cfg(test)]
impl TestRng {
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed | 1)
    }

    /// xorshift64*.
    pub(crate) fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    pub(crate) fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    pub(crate) fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next_u64() as u8).collect()
    }
}
