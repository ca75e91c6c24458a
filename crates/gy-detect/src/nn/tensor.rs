//! A single image's feature map: channels x height x width, f32, row-major.

#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub data: Vec<f32>,
}

impl Tensor {
    pub fn zeros(c: usize, h: usize, w: usize) -> Self {
        Tensor {
            c,
            h,
            w,
            data: vec![0.0; c * h * w],
        }
    }

    /// A tensor whose values `write` sets, every one of them, through the pointer to its
    /// `c * h * w` values: for kernel outputs that are written whole, which `zeros` would
    /// first clear for nothing (clearing them was ~5% of a bf16 GY pass).
    ///
    /// # Safety
    /// `write` must write all `c * h * w` values (and may not read any before writing it).
    pub unsafe fn written_by(c: usize, h: usize, w: usize, write: impl FnOnce(*mut f32)) -> Self {
        // SAFETY: the caller's promise.
        unsafe { Self::written_by_reserving(c, h, w, 0, write) }
    }

    /// [`Tensor::written_by`] with room for `extra` more values, which [`Tensor::append`]
    /// then fills without reallocating.
    ///
    /// # Safety
    /// As [`Tensor::written_by`].
    pub unsafe fn written_by_reserving(
        c: usize,
        h: usize,
        w: usize,
        extra: usize,
        write: impl FnOnce(*mut f32),
    ) -> Self {
        let n = c * h * w;
        let mut data = Vec::<f32>::with_capacity(n + extra);
        write(data.as_mut_ptr());
        // SAFETY: the caller's promise: all n values are initialised now.
        unsafe { data.set_len(n) };
        Tensor { c, h, w, data }
    }

    pub fn from_vec(c: usize, h: usize, w: usize, data: Vec<f32>) -> Self {
        assert_eq!(data.len(), c * h * w);
        Tensor { c, h, w, data }
    }

    #[inline]
    pub fn plane(&self, c: usize) -> &[f32] {
        &self.data[c * self.h * self.w..(c + 1) * self.h * self.w]
    }

    /// `other`'s channels after this tensor's, in place: [`Tensor::concat`] of the two without
    /// copying `self` (where it was made with room to spare, nothing is reallocated).
    pub fn append(&mut self, other: &Tensor) {
        assert_eq!(
            (other.h, other.w),
            (self.h, self.w),
            "concatenated maps share their size"
        );
        self.data.extend_from_slice(&other.data);
        self.c += other.c;
    }

    /// Channel-wise concatenation (all inputs share height and width).
    pub fn concat(parts: &[&Tensor]) -> Tensor {
        let (h, w) = (parts[0].h, parts[0].w);
        let mut data = Vec::with_capacity(parts.iter().map(|t| t.data.len()).sum());
        for t in parts {
            assert_eq!((t.h, t.w), (h, w), "concatenated maps share their size");
            data.extend_from_slice(&t.data);
        }
        Tensor {
            c: parts.iter().map(|t| t.c).sum(),
            h,
            w,
            data,
        }
    }
}
