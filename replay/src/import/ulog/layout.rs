//! Topic layouts as the log's definitions declare them (`F` messages), and typed access to the
//! fields of one data message.

use orthonav_filter::TimeNs;
use std::collections::HashMap;

/// Nesting limit of topic formats (PX4 nests one or two levels).
const MAX_DEPTH: usize = 8;
/// Largest topic layout accepted (bytes); a data message cannot exceed 65535 anyway.
const MAX_LAYOUT: usize = 1 << 16;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Prim {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    Bool,
    Char,
}

impl Prim {
    fn parse(s: &str) -> Option<Prim> {
        Some(match s {
            "int8_t" => Prim::I8,
            "uint8_t" => Prim::U8,
            "int16_t" => Prim::I16,
            "uint16_t" => Prim::U16,
            "int32_t" => Prim::I32,
            "uint32_t" => Prim::U32,
            "int64_t" => Prim::I64,
            "uint64_t" => Prim::U64,
            "float" => Prim::F32,
            "double" => Prim::F64,
            "bool" => Prim::Bool,
            "char" => Prim::Char,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Prim::I8 | Prim::U8 | Prim::Bool | Prim::Char => 1,
            Prim::I16 | Prim::U16 => 2,
            Prim::I32 | Prim::U32 | Prim::F32 => 4,
            Prim::I64 | Prim::U64 | Prim::F64 => 8,
        }
    }
}

/// One field of a topic layout (top level only; nested structs are skipped over).
#[derive(Debug, Clone)]
struct Field {
    name: String,
    prim: Option<Prim>,
    count: usize,
    offset: usize,
}

/// A topic's message layout: its top-level fields and size.
#[derive(Debug, Clone)]
pub(super) struct Layout {
    fields: Vec<Field>,
    /// Size in bytes of a message of this layout.
    pub(super) size: usize,
    /// Size without trailing `_padding` fields (PX4 may omit them in data messages).
    pub(super) min_size: usize,
}

impl Layout {
    fn field(&self, name: &str) -> Option<&Field> {
        self.fields.iter().find(|f| f.name == name)
    }
}

/// One `"type[n] name"` item of a format body.
struct FieldDecl {
    /// Primitive or nested format name.
    ty: String,
    /// Array length (1 for a scalar).
    count: usize,
    name: String,
}

/// Parse the `"type[n] name"` items of a format body.
fn parse_fields(body: &str) -> Option<Vec<FieldDecl>> {
    let mut out = Vec::new();
    for item in body.split(';') {
        let item = item.trim();
        if item.is_empty() {
            continue;
        }
        let (ty, name) = item.split_once(' ')?;
        let (base, count) = match ty.split_once('[') {
            Some((b, rest)) => {
                let n: usize = rest.strip_suffix(']')?.parse().ok()?;
                (b.to_string(), n)
            }
            None => (ty.to_string(), 1),
        };
        out.push(FieldDecl {
            ty: base,
            count,
            name: name.trim().to_string(),
        });
    }
    Some(out)
}

/// Layout of `name`, resolving nested formats up to `MAX_DEPTH`.
pub(super) fn layout_of(
    name: &str,
    formats: &HashMap<String, String>,
    depth: usize,
    cache: &mut HashMap<String, Option<Layout>>,
) -> Option<Layout> {
    if let Some(l) = cache.get(name) {
        return l.clone();
    }
    if depth > MAX_DEPTH {
        return None;
    }
    // Every result is cached (failures too), so hostile formats cost linear time.
    let l = build_layout(name, formats, depth, cache);
    cache.insert(name.to_string(), l.clone());
    l
}

fn build_layout(
    name: &str,
    formats: &HashMap<String, String>,
    depth: usize,
    cache: &mut HashMap<String, Option<Layout>>,
) -> Option<Layout> {
    let body = formats.get(name)?;
    let items = parse_fields(body)?;
    let mut fields = Vec::with_capacity(items.len());
    let mut off = 0usize;
    let mut min_size = 0usize;
    for FieldDecl {
        ty,
        count,
        name: fname,
    } in items
    {
        let (prim, elem) = match Prim::parse(&ty) {
            Some(p) => (Some(p), p.size()),
            None => (None, layout_of(&ty, formats, depth + 1, cache)?.size),
        };
        let size = elem.checked_mul(count)?;
        fields.push(Field {
            name: fname.clone(),
            prim,
            count,
            offset: off,
        });
        off = off.checked_add(size)?;
        if off > MAX_LAYOUT {
            return None;
        }
        if !fname.starts_with("_padding") {
            min_size = off;
        }
    }
    Some(Layout {
        fields,
        size: off,
        min_size,
    })
}

/// A decoded view of one data message.
pub(super) struct Data<'a> {
    pub(super) layout: &'a Layout,
    pub(super) payload: &'a [u8],
}

impl Data<'_> {
    fn elem(&self, f: &Field, k: usize) -> Option<f64> {
        let p = f.prim?;
        if k >= f.count {
            return None;
        }
        let o = f.offset.checked_add(k.checked_mul(p.size())?)?;
        let b = self.payload.get(o..o + p.size())?;
        Some(match p {
            Prim::I8 => b[0] as i8 as f64,
            Prim::U8 | Prim::Bool | Prim::Char => b[0] as f64,
            Prim::I16 => i16::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::U16 => u16::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::I32 => i32::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::U32 => u32::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::I64 => i64::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::U64 => u64::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::F32 => f32::from_le_bytes(b.try_into().ok()?) as f64,
            Prim::F64 => f64::from_le_bytes(b.try_into().ok()?),
        })
    }

    pub(super) fn get(&self, name: &str) -> Option<f64> {
        self.elem(self.layout.field(name)?, 0)
    }

    pub(super) fn has(&self, name: &str) -> bool {
        self.layout.field(name).is_some()
    }

    pub(super) fn arr3(&self, name: &str) -> Option<[f64; 3]> {
        let f = self.layout.field(name)?;
        Some([self.elem(f, 0)?, self.elem(f, 1)?, self.elem(f, 2)?])
    }

    pub(super) fn arr4(&self, name: &str) -> Option<[f64; 4]> {
        let f = self.layout.field(name)?;
        Some([
            self.elem(f, 0)?,
            self.elem(f, 1)?,
            self.elem(f, 2)?,
            self.elem(f, 3)?,
        ])
    }

    pub(super) fn xyz(&self, x: &str, y: &str, z: &str) -> Option<[f64; 3]> {
        Some([self.get(x)?, self.get(y)?, self.get(z)?])
    }

    /// Integer µs field (exact, not through f64).
    pub(super) fn u64_field(&self, name: &str) -> Option<u64> {
        let f = self.layout.field(name)?;
        match f.prim? {
            Prim::U64 | Prim::I64 => {
                let b = self.payload.get(f.offset..f.offset + 8)?;
                Some(u64::from_le_bytes(b.try_into().ok()?))
            }
            Prim::U32 => {
                let b = self.payload.get(f.offset..f.offset + 4)?;
                Some(u32::from_le_bytes(b.try_into().ok()?) as u64)
            }
            _ => None,
        }
    }

    pub(super) fn stamp(&self, name: &str) -> Option<TimeNs> {
        let us = i64::try_from(self.u64_field(name)?).ok()?;
        us.checked_mul(1000).map(TimeNs)
    }
}
