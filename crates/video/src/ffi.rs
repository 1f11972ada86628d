//! What `ffmpeg-next` has no safe accessor for: the codec extradata (SPS/PPS) of an opened
//! encoder and of a demuxed stream's parameters, and libavutil's allocation cap.
#![allow(unsafe_code)]

use ffmpeg_next::codec;

/// Copy `len` bytes at `ptr` (none when null or empty).
///
/// SAFETY (callers): `ptr` is null or points to at least `len` readable bytes that stay
/// valid for the duration of the call.
unsafe fn copy(ptr: *const u8, len: i32) -> Vec<u8> {
    if ptr.is_null() || len <= 0 {
        return Vec::new();
    }
    // SAFETY: non-null and `len` bytes long, per the contract above.
    unsafe { std::slice::from_raw_parts(ptr, len as usize) }.to_vec()
}

/// The extradata of an opened codec context (for libx264 with `GLOBAL_HEADER`: Annex-B SPS
/// and PPS).
pub(crate) fn context_extradata(ctx: &codec::Context) -> Vec<u8> {
    // SAFETY: `as_ptr` is the live AVCodecContext owned by `ctx`; FFmpeg keeps `extradata`
    // either null or `extradata_size` bytes long, and nothing mutates it while we hold `&ctx`.
    unsafe {
        let p = ctx.as_ptr();
        copy((*p).extradata, (*p).extradata_size)
    }
}

/// The extradata of stream parameters (for H.264 in MP4: the `avcC` record).
pub(crate) fn parameters_extradata(par: &codec::Parameters) -> Vec<u8> {
    // SAFETY: as above, for the AVCodecParameters owned by `par`.
    unsafe {
        let p = par.as_ptr();
        copy((*p).extradata, (*p).extradata_size)
    }
}

/// Cap every later FFmpeg allocation at `bytes` (`av_max_alloc`; it applies process-wide).
pub(crate) fn limit_block_size(bytes: usize) {
    // SAFETY: av_max_alloc only stores the value in a libavutil global that its allocators
    // read; it takes no pointers.
    unsafe { ffmpeg_next::ffi::av_max_alloc(bytes) }
}

#[cfg(test)]
mod tests {
    #[test]
    fn after_init_ffmpeg_refuses_blocks_over_the_cap() {
        crate::init().expect("FFmpeg");
        // SAFETY: av_malloc returns null or a block of the size asked for, freed with av_free.
        unsafe {
            let over = ffmpeg_next::ffi::av_malloc(crate::MAX_FFMPEG_BLOCK + 1);
            assert!(over.is_null(), "FFmpeg gave a block over MAX_FFMPEG_BLOCK");
            let under = ffmpeg_next::ffi::av_malloc(1 << 20);
            assert!(!under.is_null());
            ffmpeg_next::ffi::av_free(under);
        }
    }
}
