//! The page's files, embedded in the binary: `web/index.html` and `web/view.js` (ours), and
//! the pinned browser libraries under `web/vendor/` (three.js and urdf-loader, the exact
//! files their npm packages distribute, with their licences; `web/fetch-vendor.sh` fetches
//! them, and a test checks them against `web/vendor/VERSIONS`).

/// One embedded file.
#[derive(Clone, Copy, Debug)]
pub struct Asset {
    /// Its URL path.
    pub path: &'static str,
    /// Its content type.
    pub mime: &'static str,
    /// Its bytes.
    pub bytes: &'static [u8],
}

/// Every embedded file.
pub const ASSETS: &[Asset] = &[
    Asset { path: "/", mime: "text/html; charset=utf-8", bytes: include_bytes!("../../web/index.html") },
    Asset {
        path: "/vendor/three/LICENSE",
        mime: "text/plain; charset=utf-8",
        bytes: include_bytes!("../../web/vendor/three/LICENSE"),
    },
    Asset {
        path: "/vendor/three/build/three.core.js",
        mime: "text/javascript",
        bytes: include_bytes!("../../web/vendor/three/build/three.core.js"),
    },
    Asset {
        path: "/vendor/three/build/three.module.js",
        mime: "text/javascript",
        bytes: include_bytes!("../../web/vendor/three/build/three.module.js"),
    },
    Asset {
        path: "/vendor/three/examples/jsm/controls/OrbitControls.js",
        mime: "text/javascript",
        bytes: include_bytes!("../../web/vendor/three/examples/jsm/controls/OrbitControls.js"),
    },
    Asset {
        path: "/vendor/three/examples/jsm/loaders/ColladaLoader.js",
        mime: "text/javascript",
        bytes: include_bytes!("../../web/vendor/three/examples/jsm/loaders/ColladaLoader.js"),
    },
    Asset {
        path: "/vendor/three/examples/jsm/loaders/STLLoader.js",
        mime: "text/javascript",
        bytes: include_bytes!("../../web/vendor/three/examples/jsm/loaders/STLLoader.js"),
    },
    Asset {
        path: "/vendor/three/examples/jsm/loaders/TGALoader.js",
        mime: "text/javascript",
        bytes: include_bytes!("../../web/vendor/three/examples/jsm/loaders/TGALoader.js"),
    },
    Asset {
        path: "/vendor/three/examples/jsm/loaders/collada/ColladaComposer.js",
        mime: "text/javascript",
        bytes: include_bytes!("../../web/vendor/three/examples/jsm/loaders/collada/ColladaComposer.js"),
    },
    Asset {
        path: "/vendor/three/examples/jsm/loaders/collada/ColladaParser.js",
        mime: "text/javascript",
        bytes: include_bytes!("../../web/vendor/three/examples/jsm/loaders/collada/ColladaParser.js"),
    },
    Asset {
        path: "/vendor/three/package.json",
        mime: "application/json",
        bytes: include_bytes!("../../web/vendor/three/package.json"),
    },
    Asset {
        path: "/vendor/urdf-loader/LICENSE",
        mime: "text/plain; charset=utf-8",
        bytes: include_bytes!("../../web/vendor/urdf-loader/LICENSE"),
    },
    Asset {
        path: "/vendor/urdf-loader/README.md",
        mime: "text/plain; charset=utf-8",
        bytes: include_bytes!("../../web/vendor/urdf-loader/README.md"),
    },
    Asset {
        path: "/vendor/urdf-loader/package.json",
        mime: "application/json",
        bytes: include_bytes!("../../web/vendor/urdf-loader/package.json"),
    },
    Asset {
        path: "/vendor/urdf-loader/src/URDFClasses.js",
        mime: "text/javascript",
        bytes: include_bytes!("../../web/vendor/urdf-loader/src/URDFClasses.js"),
    },
    Asset {
        path: "/vendor/urdf-loader/src/URDFLoader.js",
        mime: "text/javascript",
        bytes: include_bytes!("../../web/vendor/urdf-loader/src/URDFLoader.js"),
    },
    Asset { path: "/view.js", mime: "text/javascript", bytes: include_bytes!("../../web/view.js") },
];

/// The file served at `path`.
pub fn find(path: &str) -> Option<&'static Asset> {
    ASSETS.iter().find(|a| a.path == path)
}

/// The embedded files' total size (bytes).
pub fn total_size() -> usize {
    ASSETS.iter().map(|a| a.bytes.len()).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vendored files are the ones `web/fetch-vendor.sh` fetched (their sha256 in
    /// `web/vendor/VERSIONS`), every one of them is embedded, and every licence is there.
    #[test]
    fn the_vendored_files_are_the_pinned_ones_with_their_licences() {
        let versions = include_str!("../../web/vendor/VERSIONS");
        let mut listed = 0;
        for line in versions.lines() {
            let (hash, file) = line.split_once("  ").expect("sha256sum's format");
            let path = format!("/vendor/{}", file.trim_start_matches("./"));
            let a = find(&path).unwrap_or_else(|| panic!("{path} is listed but not embedded"));
            assert_eq!(hex_sha256(a.bytes), hash, "{path} differs from what fetch-vendor.sh fetched");
            listed += 1;
        }
        let vendored = ASSETS.iter().filter(|a| a.path.starts_with("/vendor/")).count();
        assert_eq!(listed, vendored, "every embedded vendor file is listed in VERSIONS");
        for lib in ["three", "urdf-loader"] {
            let l = find(&format!("/vendor/{lib}/LICENSE")).expect("a licence");
            assert!(l.bytes.len() > 500, "{lib}'s licence text");
        }
        assert!(find("/").is_some() && find("/view.js").is_some());
    }

    /// SHA-256 (FIPS 180-4), for the check above only.
    fn hex_sha256(data: &[u8]) -> String {
        const K: [u32; 64] = [
            0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5, 0xd807aa98,
            0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786,
            0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8,
            0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13,
            0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819,
            0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a,
            0x5b9cca4f, 0x682e6ff3, 0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
            0xc67178f2,
        ];
        let mut h: [u32; 8] =
            [0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19];
        let mut msg = data.to_vec();
        msg.push(0x80);
        while msg.len() % 64 != 56 {
            msg.push(0);
        }
        msg.extend_from_slice(&((data.len() as u64) * 8).to_be_bytes());
        for block in msg.chunks_exact(64) {
            let mut w = [0u32; 64];
            for (i, c) in block.chunks_exact(4).enumerate() {
                w[i] = u32::from_be_bytes([c[0], c[1], c[2], c[3]]);
            }
            for i in 16..64 {
                let s0 = w[i - 15].rotate_right(7) ^ w[i - 15].rotate_right(18) ^ (w[i - 15] >> 3);
                let s1 = w[i - 2].rotate_right(17) ^ w[i - 2].rotate_right(19) ^ (w[i - 2] >> 10);
                w[i] = w[i - 16].wrapping_add(s0).wrapping_add(w[i - 7]).wrapping_add(s1);
            }
            let mut v = h;
            for i in 0..64 {
                let s1 = v[4].rotate_right(6) ^ v[4].rotate_right(11) ^ v[4].rotate_right(25);
                let ch = (v[4] & v[5]) ^ (!v[4] & v[6]);
                let t1 = v[7].wrapping_add(s1).wrapping_add(ch).wrapping_add(K[i]).wrapping_add(w[i]);
                let s0 = v[0].rotate_right(2) ^ v[0].rotate_right(13) ^ v[0].rotate_right(22);
                let maj = (v[0] & v[1]) ^ (v[0] & v[2]) ^ (v[1] & v[2]);
                let t2 = s0.wrapping_add(maj);
                v = [t1.wrapping_add(t2), v[0], v[1], v[2], v[3].wrapping_add(t1), v[4], v[5], v[6]];
            }
            for (a, b) in h.iter_mut().zip(v) {
                *a = a.wrapping_add(b);
            }
        }
        h.iter().map(|x| format!("{x:08x}")).collect()
    }

    #[test]
    fn sha256_meets_its_published_test_vectors() {
        assert_eq!(hex_sha256(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        assert_eq!(hex_sha256(b""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
    }
}
