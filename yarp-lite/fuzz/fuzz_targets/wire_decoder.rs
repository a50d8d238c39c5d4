//! `cargo fuzz run wire_decoder` (from yarp-lite/): every byte string through the frame,
//! handshake and Bottle decoders, as a receiving port would see it.
#![no_main]
use libfuzzer_sys::fuzz_target;
use yarp_lite::bottle::Limits;

fuzz_target!(|data: &[u8]| {
    let lim = Limits { max_bytes: 1 << 16, max_depth: 32 };
    if let Ok(Some(f)) = yarp_lite::wire::decode_frame(data, 1 << 16) {
        let _ = yarp_lite::Bottle::decode_prefix(&data[f.data_start..f.consumed], &lim);
    }
    let _ = yarp_lite::wire::decode_binary_name(data);
    let _ = yarp_lite::wire::decode_shm_descriptor(data);
    if data.len() >= 16 {
        let word = u64::from_le_bytes(data[..8].try_into().unwrap());
        let pos = u64::from_le_bytes(data[8..16].try_into().unwrap()) as usize;
        let _ = yarp_lite::wire::decode_ring_record(word, pos, 1 << 20, 1 << 16);
    }
    let _ = yarp_lite::wire::decode_text_bottle(data, 1 << 16);
    let decoded = yarp_lite::Bottle::decode_prefix(data, &lim);
    let measured = yarp_lite::Bottle::measure_prefix(data, &lim);
    if let Ok((_, n)) = decoded {
        assert_eq!(measured.ok(), Some(n), "the walker and the decoder disagree on a Bottle's length");
    }
    let _ = yarp_lite::serde::from_bytes_with_limits::<yarp_lite::Value>(data, &lim);
});
