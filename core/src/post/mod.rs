//! After the heads (SPEC 7): decoding, rotated BEV IoU, NMS.

pub mod decode;
pub mod iou;
pub mod nms;
