//! One guard against a measured CPU penalty.
//!
//! faer's matrix products run AVX/AVX-512 code and can return with the upper halves of the
//! vector registers dirty. Plain SSE code that runs next (glibc's `exp` wrapper, and this
//! crate's own loops, which are compiled for baseline x86-64) then pays a state-transition
//! penalty on every instruction: on this project's CI machine (an Intel Xeon) that made the
//! 5 million exponentials of a 1024² crowd-layer prediction take 1.2 s instead of 45 ms,
//! and the prediction 4× slower. `vzeroupper` after each product removes it.

/// Clears the upper halves of the vector registers when the CPU has AVX; a no-op elsewhere.
#[inline]
pub(crate) fn clear_upper_vector_state() {
    #[cfg(target_arch = "x86_64")]
    if let Some(avx) = pulp::core_arch::x86::Avx::try_new() {
        avx._mm256_zeroupper();
    }
}
