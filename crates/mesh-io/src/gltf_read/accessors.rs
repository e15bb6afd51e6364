//! Accessors: each checked against what its attribute allows and against its buffer view and
//! buffer (type, count, offsets, stride) before a byte is read, then read through a view that
//! cannot go out of bounds.

use super::*;

pub(super) fn component_size(c: ComponentType) -> usize {
    match c {
        ComponentType::I8 | ComponentType::U8 => 1,
        ComponentType::I16 | ComponentType::U16 => 2,
        ComponentType::U32 | ComponentType::F32 => 4,
    }
}

pub(super) fn type_width(t: Type) -> usize {
    match t {
        Type::Scalar => 1,
        Type::Vec2 => 2,
        Type::Vec3 => 3,
        Type::Vec4 | Type::Mat2 => 4,
        Type::Mat3 => 9,
        Type::Mat4 => 16,
    }
}

/// A validated accessor: element `i`, component `k` lives at `offset + i * stride + k * size`.
pub(super) struct View<'a> {
    data: &'a [u8],
    offset: usize,
    stride: usize,
    /// Elements.
    pub(super) count: usize,
    component: ComponentType,
    normalized: bool,
    zeros: bool,
}

impl View<'_> {
    pub(super) fn component(&self, i: usize, k: usize) -> f32 {
        if self.zeros {
            return 0.0;
        }
        let at = self.offset + i * self.stride + k * component_size(self.component);
        let b = &self.data[at..];
        let n = self.normalized;
        match self.component {
            ComponentType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            ComponentType::U8 if n => f32::from(b[0]) / 255.0,
            ComponentType::U16 if n => f32::from(u16::from_le_bytes([b[0], b[1]])) / 65535.0,
            ComponentType::I8 if n => (f32::from(b[0] as i8) / 127.0).max(-1.0),
            ComponentType::I16 if n => (f32::from(i16::from_le_bytes([b[0], b[1]])) / 32767.0).max(-1.0),
            ComponentType::U8 => f32::from(b[0]),
            ComponentType::U16 => f32::from(u16::from_le_bytes([b[0], b[1]])),
            ComponentType::I8 => f32::from(b[0] as i8),
            ComponentType::I16 => f32::from(i16::from_le_bytes([b[0], b[1]])),
            ComponentType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
        }
    }

    pub(super) fn index(&self, i: usize) -> u32 {
        if self.zeros {
            return 0;
        }
        let b = &self.data[self.offset + i * self.stride..];
        match self.component {
            ComponentType::U8 => u32::from(b[0]),
            ComponentType::U16 => u32::from(u16::from_le_bytes([b[0], b[1]])),
            _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        }
    }
}

/// Checks an accessor against what the attribute allows and against its buffer, returning a
/// reader that cannot go out of bounds.
pub(super) fn view<'a>(
    root: &Root,
    buffers: &'a [Vec<u8>],
    index: usize,
    types: &[Type],
    components: &[(ComponentType, bool)],
    what: &str,
) -> Parse<View<'a>> {
    let place = format!("accessors[{index}] ({what})");
    let acc = root
        .accessors
        .get(index)
        .ok_or_else(|| malformed(&place, "does not exist"))?;
    let (Checked::Valid(ty), Checked::Valid(GenericComponentType(ct))) = (&acc.type_, &acc.component_type) else {
        return Err(malformed(&place, "invalid type or componentType"));
    };
    if !types.contains(ty) {
        return Err(malformed(&place, format!("type {ty:?} is not allowed for {what}")));
    }
    let normalized = acc.normalized;
    if !components
        .iter()
        .any(|&(c, n)| c == *ct && (n == normalized || c == ComponentType::F32))
    {
        return Err(malformed(
            &place,
            format!(
                "componentType {ct:?}{} is not allowed for {what}",
                if normalized { " normalized" } else { "" }
            ),
        ));
    }
    if acc.sparse.is_some() {
        return Err(unsupported(format!("{place}: sparse accessors")));
    }
    let count = usize::try_from(acc.count.0).map_err(|_| malformed(&place, "count too large"))?;
    let width = type_width(*ty);
    let elem = width * component_size(*ct);
    let Some(view_index) = acc.buffer_view else {
        // No buffer view and no sparse storage: all zeros, as the spec says. Bound the count by
        // what a file could plausibly describe, so a lying count cannot allocate gigabytes.
        if count > MAX_OUTPUT_VERTICES {
            return Err(malformed(&place, format!("count {count} without a buffer view")));
        }
        return Ok(View {
            data: &[],
            offset: 0,
            stride: 0,
            count,
            component: *ct,
            normalized,
            zeros: true,
        });
    };
    let bv_place = format!("bufferViews[{}]", view_index.value());
    let bv = root
        .buffer_views
        .get(view_index.value())
        .ok_or_else(|| malformed(&place, "its buffer view does not exist"))?;
    let data = buffers
        .get(bv.buffer.value())
        .ok_or_else(|| malformed(&bv_place, "its buffer does not exist"))?;
    let bv_offset = bv.byte_offset.map_or(0, |o| o.0) as usize;
    let bv_len = bv.byte_length.0 as usize;
    if bv_offset.checked_add(bv_len).is_none_or(|end| end > data.len()) {
        return Err(malformed(
            bv_place,
            format!(
                "bytes {bv_offset}..+{bv_len} run past its buffer of {} bytes",
                data.len()
            ),
        ));
    }
    let stride = bv.byte_stride.map_or(elem, |s| s.0);
    if stride < elem {
        return Err(malformed(
            bv_place,
            format!("byteStride {stride} is smaller than an element ({elem} bytes)"),
        ));
    }
    let acc_offset = acc.byte_offset.map_or(0, |o| o.0) as usize;
    if count > 0 {
        let needed = (count - 1)
            .checked_mul(stride)
            .and_then(|x| x.checked_add(acc_offset + elem))
            .ok_or_else(|| malformed(&place, "size overflows"))?;
        if needed > bv_len {
            return Err(malformed(
                &place,
                format!("needs {needed} bytes but its buffer view has {bv_len}"),
            ));
        }
    }
    Ok(View {
        data,
        offset: bv_offset + acc_offset,
        stride,
        count,
        component: *ct,
        normalized,
        zeros: false,
    })
}
