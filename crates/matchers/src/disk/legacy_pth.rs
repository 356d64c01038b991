//! A reader for PyTorch's legacy (pre-1.6, non-zip) serialisation, in which
//! `disk-depth-save.pth` is written; candle 0.11's `pickle` reads only the zip format.
//! Hand-written from `torch/serialization.py`'s `_legacy_save`: five pickles (the magic
//! number, the protocol version 1001, `sys_info`, the object with each storage as a persistent
//! id `('storage', FloatStorage, key, location, numel, None)`, the sorted storage keys), then
//! each storage in that order as an 8-byte little-endian element count and its raw bytes.
//! The pickles are parsed by candle's own [`Stack`]; tensors are rebuilt
//! (`_rebuild_tensor_v2`) with [`Object::into_tensor_info`], contiguous ones only, each storage's
//! element size taken from the tensors that view it.

use std::collections::HashMap;
use std::io::Cursor;
use std::path::Path;

use candle_core::pickle::{Object, Stack};
use candle_core::{Device, Result, Tensor};

/// `pickle.dumps(0x1950a86a20f9469cfc6c, protocol=2)`: the legacy format's magic number.
const MAGIC: [u8; 15] = [0x80, 0x02, 0x8a, 0x0a, 0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19, 0x2e];
const PROTOCOL_VERSION: i32 = 1001;

fn pickle(r: &mut Cursor<&[u8]>) -> Result<Object> {
    let mut s = Stack::empty();
    s.read_loop(r)?;
    s.finalize()
}

/// The tensors of the state dict under `key` (or the top-level dict), by name.
pub(crate) fn read_state_dict(path: &Path, key: Option<&str>) -> Result<HashMap<String, Tensor>> {
    let bytes = std::fs::read(path)?;
    if !bytes.starts_with(&MAGIC) {
        candle_core::bail!("not a legacy PyTorch file (magic number)");
    }
    let mut r = Cursor::new(&bytes[MAGIC.len()..]);
    match pickle(&mut r)? {
        Object::Int(PROTOCOL_VERSION) => {}
        other => candle_core::bail!("unsupported legacy protocol version {other:?}"),
    }
    let _sys_info = pickle(&mut r)?;
    let obj = pickle(&mut r)?;
    let keys = match pickle(&mut r)? {
        Object::List(k) => k.into_iter().map(|k| k.unicode().map_err(|o| candle_core::Error::Msg(format!("storage key {o:?}")))).collect::<Result<Vec<_>>>()?,
        other => candle_core::bail!("storage keys: {other:?}"),
    };
    let obj = match key {
        Some(key) => match obj {
            Object::Dict(kv) => kv.into_iter().find(|(k, _)| *k == Object::Unicode(key.to_owned())).map(|(_, v)| v).ok_or_else(|| candle_core::Error::Msg(format!("key {key} not found")))?,
            other => other,
        },
        None => obj,
    };
    let Object::Dict(kv) = obj else { candle_core::bail!("not a state dict") };
    let mut infos = Vec::new();
    for (name, value) in kv {
        if let Some(info) = value.into_tensor_info(name, Path::new(""))? {
            infos.push(info);
        }
    }
    // each storage's element size, from the tensors that view it (a storage no tensor of the
    // dict views cannot be stepped over unless it is the last)
    let elem: HashMap<&str, usize> = infos.iter().map(|i| (i.path.trim_start_matches('/'), i.dtype.size_in_bytes())).collect();
    // the storages, in the order of the keys: (start byte, element count)
    let mut pos = MAGIC.len() + r.position() as usize;
    let mut storages: HashMap<String, (usize, usize)> = HashMap::new();
    let last = keys.len().saturating_sub(1);
    for (n, k) in keys.into_iter().enumerate() {
        let head = bytes.get(pos..pos + 8).ok_or_else(|| candle_core::Error::Msg("truncated storage".into()))?;
        let numel = u64::from_le_bytes(head.try_into().expect("8 bytes")) as usize;
        pos += 8;
        let size = match elem.get(k.as_str()) {
            Some(&e) => e,
            None if n == last => 0,
            None => candle_core::bail!("storage {k} is viewed by no tensor of the state dict (element size unknown)"),
        };
        storages.insert(k, (pos, numel));
        pos = numel.checked_mul(size).and_then(|b| pos.checked_add(b)).ok_or_else(|| candle_core::Error::Msg("storage size".into()))?;
    }
    let mut out = HashMap::new();
    for info in infos {
        if !info.layout.is_contiguous() {
            candle_core::bail!("{}: non-contiguous tensor", info.name);
        }
        let es = info.dtype.size_in_bytes();
        let skey = info.path.trim_start_matches('/');
        let &(start, numel) = storages.get(skey).ok_or_else(|| candle_core::Error::Msg(format!("{}: no storage {skey}", info.name)))?;
        // the layout's offset is in bytes (candle's `rebuild_args`)
        let off = info.layout.start_offset();
        let n = info.layout.shape().elem_count();
        if off / es + n > numel {
            candle_core::bail!("{}: outside its storage", info.name);
        }
        let data = bytes.get(start + off..start + off + es * n).ok_or_else(|| candle_core::Error::Msg("truncated storage".into()))?;
        let t = Tensor::from_raw_buffer(data, info.dtype, info.layout.shape().dims(), &Device::Cpu)?;
        out.insert(info.name, t);
    }
    Ok(out)
}
