//! The e-puck's SerCom lines (docs/bridge.md): whatever the bytes, a request line and a reply
//! line to every request parse to a value or a named error, never a panic; a request that
//! parses formats to a line that parses again (speeds clamped to the firmware's range).

use bridge::sercom::{Reply, Request};

pub fn check(data: &[u8]) {
    let Ok(line) = std::str::from_utf8(data) else { return };
    if let Ok(request) = Request::parse(line) {
        Request::parse(request.line().trim_end()).expect("a formatted request parses");
    }
    let requests = [
        Request::SetSpeed { left: 100, right: -100 },
        Request::ReadSpeed,
        Request::ReadProximity,
        Request::ReadSteps,
        Request::SetSteps { left: 0, right: 0 },
        Request::Stop,
        Request::Version,
        Request::Reset,
    ];
    for request in &requests {
        let _ = Reply::parse(request, line);
    }
}
