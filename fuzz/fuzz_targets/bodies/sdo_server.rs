// The body of the `sdo_server` fuzz target, shared with tests/fuzz_seeds.rs (which runs it over
// fuzz/seeds/sdo_server on the stable toolchain).

use urcan::canopen::abort::AbortCode;
use urcan::canopen::sdo::codec::Response;
use urcan::canopen::sdo::server::{ObjectAccess, SdoServer};
use urcan::canopen::CanFrame;

struct Od(Vec<u8>);

impl ObjectAccess for Od {
    fn read(&mut self, index: u16, _sub: u8) -> Result<Vec<u8>, AbortCode> {
        match index {
            0x1000 => Ok(vec![0x92, 0x01, 0x02, 0x00]),
            0x2000 => Ok(self.0.clone()),
            _ => Err(AbortCode::ObjectDoesNotExist),
        }
    }
    fn write(&mut self, index: u16, _sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        match index {
            0x2000 => {
                self.0 = data.to_vec();
                Ok(())
            }
            0x1000 => Err(AbortCode::WriteOfReadOnly),
            _ => Err(AbortCode::ObjectDoesNotExist),
        }
    }
}

pub fn sdo_server(data: &[u8]) {
    let mut server = SdoServer::new(5).unwrap();
    let mut od = Od(vec![0; 40]);
    let mut now = urcan::canopen::Monotonic::ZERO;
    for chunk in data.chunks(9) {
        let (dt, payload) = chunk.split_first().unwrap();
        now += *dt as u64 * 10_000;
        let step = server.poll(now);
        for f in step.frames.iter() {
            assert!(Response::decode(f.data()).is_ok() || f.len() == 8);
        }
        let frame = CanFrame::new(0x605, payload).unwrap();
        let step = server.handle(&frame, now, &mut od);
        for f in &step.frames {
            assert_eq!(f.id(), 0x585);
            assert_eq!(f.len(), 8);
        }
    }
}
