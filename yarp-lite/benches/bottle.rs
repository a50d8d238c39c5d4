//! Codec speed: Bottle and serde encode/decode of a 23-float64 joint vector, and the wire
//! frame decoder. `cargo bench -p yarp-lite --bench bottle`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use yarp_lite::{wire, Bottle, Value};

fn codecs(c: &mut Criterion) {
    let v: Vec<f64> = (0..23).map(|i| i as f64 * 0.1).collect();
    let b: Bottle = v.iter().map(|x| Value::Float64(*x)).collect();
    let bytes = b.encode();
    let mut out = Vec::with_capacity(256);
    c.bench_function("bottle_encode_23f64", |k| {
        k.iter(|| {
            out.clear();
            black_box(&b).encode_into(&mut out);
        })
    });
    c.bench_function("bottle_decode_23f64", |k| k.iter(|| Bottle::decode(black_box(&bytes)).unwrap()));
    c.bench_function("serde_encode_vec23", |k| {
        k.iter(|| {
            out.clear();
            yarp_lite::serde::to_bytes_into(black_box(&v), &mut out).unwrap();
        })
    });
    let mut place: Vec<f64> = Vec::with_capacity(23);
    c.bench_function("serde_decode_in_place_vec23", |k| {
        k.iter(|| yarp_lite::serde::from_bytes_in_place(black_box(&bytes), &mut place).unwrap())
    });
    let mut frame = Vec::new();
    wire::encode_message(&wire::Command::Data { reply: false, envelope: None }, &bytes, &mut frame);
    c.bench_function("wire_decode_frame", |k| k.iter(|| wire::decode_frame(black_box(&frame), 1 << 20).unwrap()));
    let text = b.to_text();
    c.bench_function("bottle_text_parse_23f64", |k| k.iter(|| Bottle::from_text(black_box(&text)).unwrap()));
}

criterion_group!(benches, codecs);
criterion_main!(benches);
