//! The shared-memory messages as another process could leave them: any bytes decoded
//! ([`transport::codec`]), checked (CRC-32, keyed MAC); a valid message survives a round trip
//! bit for bit, and a mutated one is refused by the MAC.

use transport::codec::{
    decode_command, decode_sample, encode_command, encode_sample, COMMAND_BYTES, SAMPLE_BYTES,
};
use transport::wire::LinkKey;

use crate::Gen;

fn key(g: &mut Gen) -> LinkKey {
    let mut b = [0u8; 32];
    g.bytes(&mut b);
    let hex: String = b.iter().map(|x| format!("{x:02x}")).collect();
    LinkKey::from_hex(&hex).expect("64 hex digits")
}

pub fn messages(g: &mut Gen) {
    let k = key(g);
    let mut sb = [0u8; SAMPLE_BYTES];
    g.bytes(&mut sb);
    let mut s = decode_sample(&sb);
    let _ = (s.is_intact(), k.verify_sample(&s));
    // Any bytes come back as they were.
    let mut again = [0u8; SAMPLE_BYTES];
    encode_sample(&s, &mut again);
    assert_eq!(sb, again, "sample bytes changed in a round trip");
    // Sealed and signed, then damaged: refused by the MAC whatever the damage.
    s.seal();
    k.sign_sample(&mut s);
    assert!(s.is_intact() && k.verify_sample(&s));
    encode_sample(&s, &mut sb);
    let clean = sb;
    g.mutate(&mut sb);
    let d = decode_sample(&sb);
    assert_eq!(
        sb == clean,
        k.verify_sample(&d),
        "a damaged sample passed the MAC"
    );

    let mut cb = [0u8; COMMAND_BYTES];
    g.bytes(&mut cb);
    let mut c = decode_command(&cb);
    let _ = (c.is_intact(), k.verify_command(&c));
    let mut again = [0u8; COMMAND_BYTES];
    encode_command(&c, &mut again);
    assert_eq!(cb, again, "command bytes changed in a round trip");
    c.seal();
    k.sign_command(&mut c);
    assert!(c.is_intact() && k.verify_command(&c));
    encode_command(&c, &mut cb);
    let clean = cb;
    g.mutate(&mut cb);
    let d = decode_command(&cb);
    assert_eq!(
        cb == clean,
        k.verify_command(&d),
        "a damaged command passed the MAC"
    );
    // Hex keys: any string gives a key or an error.
    let mut kb = [0u8; 66];
    g.bytes(&mut kb);
    let n = g.below(kb.len() + 1);
    let _ = LinkKey::from_hex(&String::from_utf8_lossy(&kb[..n]));
}
